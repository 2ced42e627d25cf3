"""Communication graphs between a case's agents (one per generator): the published IEEE 39
files, generated ones for any N, and those derived from a case's Kron reduction (``for_case``);
graph utilities (``graph``)."""
