class Droop:
    """A third-party droop law, registered under dess.controllers."""
    def __init__(self, agent_id, Ts, k=0.3):
        self.k = k

    def step(self, own, neighbours):
        return -self.k * own["d_omega"]
