"""Simulated time for the CAN driver and the actuator emulator: tests advance it by hand."""


class SimTime:
    """A clock the test advances; ``sleep`` advances it and lets the emulator answer."""

    def __init__(self):
        self.now = 1000.0
        self.pollers = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds
        for poll in self.pollers:
            poll()
