"""What the live control port drives, for the server tests: counts every control that reached it
(each is answered 202)."""


class FakeSession:
    def __init__(self):
        self.tposes = 0  # every control counts: /tpose, /squat and /reset

    def request_tpose(self):
        self.tposes += 1

    def request_squat(self):
        self.tposes += 1

    def request_reset(self):
        self.tposes += 1

    def status(self):
        return "frames 12 | latency –"
