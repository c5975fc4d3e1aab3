# The board's hardware behind one small class (RP2040 pin-out by default); tests use a
# fake with the same methods. Link: USB CDC (stdin/stdout) or a hardware UART.
import sys
import time

import machine
import micropython

from proto_spec import BAUD, RESETS

TRIGGER_PINS = (2, 3, 4, 5, 6, 7, 8, 9)
ECHO_PINS = (10, 11, 12, 13, 14, 15, 16, 17)
SERVO_PIN = 18
MOTOR_PWM = (19, 21)
MOTOR_DIR = (20, 22)
ENCODER_PINS = (26, 27)


class Hal:
    def __init__(self, uart_id=None):
        self.trig = [machine.Pin(p, machine.Pin.OUT, value=0) for p in TRIGGER_PINS]
        self.echo = [machine.Pin(p, machine.Pin.IN) for p in ECHO_PINS]
        self.rise = [0] * 8
        self.width = [0] * 8
        for i, pin in enumerate(self.echo):
            pin.irq(self._echo_irq(i), machine.Pin.IRQ_RISING | machine.Pin.IRQ_FALLING)
        self.servo = machine.PWM(machine.Pin(SERVO_PIN), freq=50)
        self.pwm = [machine.PWM(machine.Pin(p), freq=1000) for p in MOTOR_PWM]
        self.dir = [machine.Pin(p, machine.Pin.OUT, value=1) for p in MOTOR_DIR]
        self.enc = [0, 0]
        for side, p in enumerate(ENCODER_PINS):
            machine.Pin(p, machine.Pin.IN, machine.Pin.PULL_UP).irq(
                self._enc_irq(side), machine.Pin.IRQ_RISING)
        self.wdt = None
        if uart_id is None:
            micropython.kbd_intr(-1)  # a 0x03 byte is data here, not Ctrl-C
            import select
            self.poller = select.poll()
            self.poller.register(sys.stdin, select.POLLIN)
            self.uart = None
        else:
            self.uart = machine.UART(uart_id, BAUD)

    def _echo_irq(self, i):
        def handler(pin):
            now = time.ticks_us()
            if pin.value():
                self.rise[i] = now
            elif self.rise[i]:
                self.width[i] = time.ticks_diff(now, self.rise[i])
        return handler

    def _enc_irq(self, side):
        def handler(pin):
            self.enc[side] += 1
        return handler

    def ticks_ms(self):
        return time.ticks_ms()

    def ticks_diff(self, a, b):
        return time.ticks_diff(a, b)

    def fire(self, sensors):
        for i in sensors:
            self.rise[i] = 0
            self.width[i] = 0
        for i in sensors:
            self.trig[i].value(1)
        time.sleep_us(10)
        for i in sensors:
            self.trig[i].value(0)

    def echo_us(self, i):
        return self.width[i]

    def servo_us(self, us):
        self.servo.duty_ns(int(us * 1000))

    def motor(self, side, duty255, forward):
        self.dir[side].value(1 if forward else 0)
        self.pwm[side].duty_u16(duty255 * 257)

    def encoder_count(self, side):
        return self.enc[side]

    def uart_read(self):
        if self.uart is not None:
            return self.uart.read()
        data = b""
        while self.poller.poll(0):
            data += sys.stdin.buffer.read(1)
        return data

    def uart_write(self, data):
        if self.uart is not None:
            self.uart.write(data)
        else:
            sys.stdout.buffer.write(data)

    def reset_cause(self):
        c = machine.reset_cause()
        if c == machine.WDT_RESET:
            return RESETS["watchdog"]
        if c == machine.PWRON_RESET:
            return RESETS["power_on"]
        return RESETS["software"]

    def wdt_start(self):
        self.wdt = machine.WDT(timeout=500)

    def wdt_feed(self):
        if self.wdt is not None:
            self.wdt.feed()
