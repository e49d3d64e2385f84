"""Tiny worlds for testing the runner's mechanics (pacing, commands, replies, faults) in isolation."""

from __future__ import annotations


class CounterWorld:
    """Counts steps; ``handle`` echoes or fails; a ``"boom"`` command makes the next step raise."""

    def __init__(self, step_cost_s: float = 0.0):
        self.steps = 0
        self.handled = 0
        self.faults: list[str] = []
        self.explode = False
        self.step_cost_s = step_cost_s
        self.slow_steps = 0  # steps of 50 ms still to take ("slow2")
        self._pending: list[int] = []

    def handle(self, command):
        self.handled += 1
        if command == "bad":
            raise ValueError("bad command")
        if command == "boom":
            self.explode = True
        if command == "slow":
            self.step_cost_s = 0.05
        if command == "slow2":  # the next two steps take 50 ms each
            self.slow_steps = 2
        if command == "stall":  # one step of a second: the loop answers nothing meanwhile
            self.step_cost_s = 1.0
        if command == "stall5":  # one step of five seconds
            self.step_cost_s = 5.0
        if command == "heavy":  # every step 1.5 ms from now on: the loop cannot keep 1 kHz
            self.step_cost_s = 0.0015
        if command == "light":
            self.step_cost_s = 0.0
        return {"echo": command, "steps": self.steps}

    def step(self) -> None:
        if self.slow_steps:
            self.slow_steps -= 1
            self.step_cost_s = 0.05
        if self.step_cost_s:
            import time

            end = time.perf_counter() + self.step_cost_s
            while time.perf_counter() < end:
                pass
            self.step_cost_s = 0.0 if self.step_cost_s > 0.01 else self.step_cost_s
        if self.explode:
            self.explode = False
            raise RuntimeError("step exploded")
        self.steps += 1
        self._pending.append(self.steps)

    def drain_samples(self):
        out, self._pending = self._pending, []
        return out or None

    def snapshot(self) -> dict:
        return {"steps": self.steps, "handled": self.handled, "faults": list(self.faults)}

    def fault(self, exc: Exception, latch: bool = True) -> None:
        self.faults.append(f"{type(exc).__name__}: {exc}")


def faulty_world(**kwargs):
    """The real :class:`~console.sim.world.World` whose ticks raise from 0.2 s on, once per life of the
    process (a reset brings back a healthy world): the runner's fault path end to end."""
    from console.sim.world import World

    class FaultyWorld(World):
        faults_left = 1

        def step(self):
            if self.t_s >= 0.2 and FaultyWorld.faults_left > 0 and self.fault_info is None:
                FaultyWorld.faults_left -= 1
                raise ValueError("f_max_n (25.0) exceeds the actuator's tau_max_n (20.0)")
            super().step()

    return FaultyWorld(**kwargs)
