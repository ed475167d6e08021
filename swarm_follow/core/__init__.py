"""The pure core: the arithmetic of following, with no I/O.

Geometry (:mod:`.geo`), formations and their frame (:mod:`.formations`, :mod:`.formation_frame`), slot
assignment, the wire codec (:mod:`.wire`), the master estimators (:mod:`.estimation`), the follower laws
and their default gains (:mod:`.controllers`, :mod:`.gains`, :mod:`.lawparams`), the safety filter's pure
parts (:mod:`.safety`), packet plausibility and reception statistics, and the metrics.

Nothing here imports an event loop, a socket, MAVLink, a loop-design or plotting library, pandas or a UI
toolkit; the import-linter contracts in ``pyproject.toml`` hold that, and the test suite runs them. The
nodes, the simulator, the runner, the benchmark and the ground station are shells around this package.
"""
