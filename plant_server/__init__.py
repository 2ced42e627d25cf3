"""The grid: case data (IEEE 39 and the other shipped cases; PSS/E raw + dyr and MATPOWER
files through ``cases``), power flow, network algebra, the classical and detailed machine
models on one base (``plant``: the registry), linearisation and the linear closed loop
(``linear``, ``loop``), metrics.

Pure physics (numpy/numba); the Zenoh plant process is ``plant_server.server``.
"""
