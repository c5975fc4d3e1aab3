# A HAL for the tests: time moves only when the test says, echoes come from distances.
class FakeHal:
    def __init__(self, cause=1):
        self.now = 0
        self.cause = cause
        self.dist_mm = [0] * 8
        self.fired = []
        self.armed = [False] * 8
        self.servo = None
        self.motors = [(0, True), (0, True)]
        self.enc = [0, 0]
        self.rx = bytearray()
        self.tx = bytearray()
        self.wdt_started = False
        self.feeds = 0

    def ticks_ms(self):
        return self.now

    def ticks_diff(self, a, b):
        return a - b

    def fire(self, sensors):
        self.fired.append(tuple(sensors))
        for i in sensors:
            self.armed[i] = True

    def echo_us(self, i):
        # width of a real echo: 2 d / 343 m/s, in whole microseconds
        if not self.armed[i] or not self.dist_mm[i]:
            return 0
        return self.dist_mm[i] * 2000 // 343

    def servo_us(self, us):
        self.servo = us

    def motor(self, side, duty, forward):
        self.motors[side] = (duty, forward)

    def encoder_count(self, side):
        return self.enc[side]

    def uart_read(self):
        data = bytes(self.rx)
        self.rx = bytearray()
        return data

    def uart_write(self, data):
        self.tx += data

    def reset_cause(self):
        return self.cause

    def wdt_start(self):
        self.wdt_started = True

    def wdt_feed(self):
        self.feeds += 1
