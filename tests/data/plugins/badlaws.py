"""Controllers that misbehave, for tests of the plug-in contract (tests/agents/test_plugins.py)."""
import math


class NoStep:
    def __init__(self, agent_id, Ts):
        pass


class Raises:
    """Raises every third step; otherwise a droop."""
    def __init__(self, agent_id, Ts, k=0.2):
        self.k, self.n = k, 0

    def step(self, own, neighbours):
        self.n += 1
        if self.n % 3 == 0:
            raise RuntimeError("boom")
        return -self.k * own["d_omega"]


class ReturnsNaN(Raises):
    def step(self, own, neighbours):
        self.n += 1
        return math.nan if self.n % 2 == 0 else -self.k * own["d_omega"]


class ReturnsText(Raises):
    def step(self, own, neighbours):
        return "0.1"


class Shared:
    """Not deterministic per agent: a counter shared by every instance in the process, so a replay
    of all agents in one process differs from the run, where each agent is its own process."""
    calls = 0
    uses_neighbours = True

    def __init__(self, agent_id, Ts, k=0.2):
        self.k = k

    def step(self, own, neighbours):
        Shared.calls += 1
        return -self.k * own["d_omega"] + 1e-9 * Shared.calls


class NoLinear:
    def __init__(self, agent_id, Ts, gain=1.0, mode="a", n=2, on=True):
        self.gain = gain

    def step(self, own, neighbours):
        return 0.0


class WrongLinear:
    """Declares a linear form that is not its step(): the gain on d_omega is off by 10 %."""
    def __init__(self, agent_id, Ts, k=0.2):
        self.k = k

    def step(self, own, neighbours):
        return -self.k * own["d_omega"]

    def linear_form(self, n_neighbours):
        return [], [], [], [[-1.1 * self.k, 0.0, 0.0]]


class LongMemory:
    """Its output is its speed 40 samples ago: a memory too long to derive a linear form from."""
    def __init__(self, agent_id, Ts):
        self.past = [0.0] * 40

    def step(self, own, neighbours):
        self.past.append(own["d_omega"])
        return -0.1 * self.past.pop(0)
