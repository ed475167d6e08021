"""The simulated copter's parameter protocol on one channel (ArduPilot's ``GCS_Param.cpp``):
PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, and the echo of a change on every link."""

from __future__ import annotations

from typing import Any

from swarm_follow.sim.endpoint.channel import Channel, M

_NO_INDEX = 65535  # param_index -1 as a uint16
BANNER = ("ArduCopter V4.7.0-dev (swarm-follow sim)", "Frame: QUAD/X")


class _ParamChanged:
    """Internal event: a parameter changed (every link echoes PARAM_VALUE)."""

    def __init__(self, name: str, index: int) -> None:
        self.name = name
        self.index = index


class ParamProtocol(Channel):
    """Parameters read and set over MAVLink."""

    def _param_names(self) -> list[str]:
        if self.copter.params["FOLL_ENABLE"] == 0:  # AP_PARAM_FLAG_ENABLE: the disabled group is hidden
            return [n for n in self.copter.params if not n.startswith("FOLL_") or n == "FOLL_ENABLE"]
        return list(self.copter.params)

    def _send_param(self, name: str, index: int) -> None:
        c = self.copter
        self.send(
            M.MAVLink_param_value_message(
                name.encode(), c.params[name], int(c.param_type(name)), len(self._param_names()), index
            )
        )

    def _on_param_request_list(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        for text in BANNER:  # ArduPilot sends its banner first ("a convenient way to get extra information")
            self.send_text(M.MAV_SEVERITY_INFO, text)
        for i, name in enumerate(self._param_names()):
            self._send_param(name, i)

    def _on_param_request_read(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        names = self._param_names()
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(names[msg.param_index], msg.param_index)
            return
        pid = _param_id(msg.param_id)
        canonical = self.copter.resolve_param(pid)
        if canonical is None:
            return  # ArduPilot answers nothing for an unknown name
        c = self.copter
        # ArduPilot answers a by-name read under the name asked for, with param_index -1 (65535 on the wire)
        self.send(
            M.MAVLink_param_value_message(
                pid.encode(), c.params[canonical], int(c.param_type(canonical)), len(names), _NO_INDEX
            )
        )

    def _on_param_set(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        pid = _param_id(msg.param_id)
        canonical = self.copter.resolve_param(pid)
        if canonical is None or self.copter.set_param(pid, msg.param_value) is None:
            return
        event = _ParamChanged(canonical, _NO_INDEX)  # echoed on every link with param_index -1, as ArduPilot
        for listener in list(self.copter.listeners):
            listener(event)  # type: ignore[arg-type]


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip()
