"""Process applications on the process skeleton (:mod:`dess.runtime.process`): the launcher of
``dess run`` (``run``, its fault handling ``run_faults``, its summary ``run_finish``), the conformance hub of ``dess
agent-check`` (``agent_check``), the hub process of ``dess router`` (``router``) and the
request/confirm client of ``dess links set`` (``links``). Each starts or is a Zenoh process;
the commands are their thin argparse adapters."""
