"""The field ground station (``swarm-follow gcs``): one terminal screen to watch and command the swarm.

* :mod:`swarm_follow.gcs.model`: pure state and arithmetic (link health levels, broadcast packet rate and
  loss from sequence numbers, slot error and the formation's RMS over a window, the plan-view raster).
* :mod:`swarm_follow.gcs.commands`: the bulk and per-vehicle commands and their per-vehicle outcomes.
* :mod:`swarm_follow.gcs.forward`: MAVLink forwarding to other ground stations (MAVProxy's ``--out``).
* :mod:`swarm_follow.gcs.state`: what the screen shows, as data (vehicles, broadcast senders, roles, events,
  table cells, plan marks, health lines), without textual.
* :mod:`swarm_follow.gcs.app`: the textual view and its I/O tasks and :func:`~swarm_follow.gcs.app.run_gcs`.
"""
