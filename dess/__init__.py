"""dess: runtime for testing distributed controllers of fast energy storage (DESS).

The runtime and the tools around the model, in layers (docs/architecture.md): ``config`` (the
scenario, its events, errors, the file writer), ``runtime`` (wire, transport, links, the process
skeleton), ``log`` (MCAP recording, reading, verify, report), ``studies`` (the in-process loop,
CCT, eigenvalues, sweeps, the paper's comparison, figures), ``apps`` (the process applications:
the launcher of ``dess run``, the conformance hub, the router, the links client) and
``commands`` with ``cli`` (thin argparse adapters). The grid lives in ``plant_server``, the
controllers in ``agents``, the communication graphs in ``topology``.
"""
__version__ = "0.1.0"
