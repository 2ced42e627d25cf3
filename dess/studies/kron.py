"""The Kron-reduced network at the generator terminal buses (Fig. 2 of the paper): the couplings
the paper's communication graph is derived from."""
from __future__ import annotations


def kron_data(case=None):
    """(terminal buses, |B|): the generator buses in machine order and the absolute susceptance
    matrix of the network Kron-reduced to them (pre-fault, the case's power flow; ``case``: a
    loaded case, default IEEE 39)."""
    import numpy as np
    from plant_server.plant import shared_network
    case, _pf, net = shared_network(case)
    Y = net.kron_terminal()
    return [int(b) for b in case.gen_buses], np.abs(Y.imag)
