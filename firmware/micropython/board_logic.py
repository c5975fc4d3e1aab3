# The board's arithmetic, the same as firmware/arduino/board_logic.cpp (integers only).
HEAD_LIMIT_CDEG = 17000
SERVO_CENTER_US = 1500
SERVO_US_PER_LIMIT = 1000


def echo_to_mm(width_us, max_mm):
    """Echo pulse width (us) -> range (mm) at 343 m/s there and back; 0 = no echo."""
    mm = width_us * 343 // 2000
    return 0 if width_us <= 0 or mm > max_mm else mm


def clip_head(target_cdeg):
    """(clipped target, was it clipped)."""
    if target_cdeg > HEAD_LIMIT_CDEG:
        return HEAD_LIMIT_CDEG, True
    if target_cdeg < -HEAD_LIMIT_CDEG:
        return -HEAD_LIMIT_CDEG, True
    return target_cdeg, False


def head_step(pos_mcdeg, target_cdeg, rate_cdeg_s, dt_ms):
    """Head position (1e-3 cdeg) one step toward the target, at most rate * dt."""
    target = target_cdeg * 1000
    step = rate_cdeg_s * dt_ms
    if target > pos_mcdeg:
        return pos_mcdeg + step if target - pos_mcdeg > step else target
    return pos_mcdeg - step if pos_mcdeg - target > step else target


def servo_us(angle_cdeg):
    """Servo pulse width (us, may be fractional as half-us ticks on the Mega)."""
    return SERVO_CENTER_US + angle_cdeg * SERVO_US_PER_LIMIT / HEAD_LIMIT_CDEG


def clamp_wheel(mm_s, max_mm_s):
    """A commanded wheel speed within +-max_mm_s (the fastest wheel speed; what ODOM reports)."""
    limit = min(max_mm_s, 32767)
    return max(-limit, min(limit, mm_s))


def wheel_duty(mm_s, max_mm_s):
    """PWM duty 0..255 for a wheel speed; full duty at max_mm_s."""
    if max_mm_s <= 0:
        return 0
    return min(255, abs(mm_s) * 255 // max_mm_s)


def deadman_expired(elapsed_ms, deadman_ms):
    return elapsed_ms > deadman_ms


def trunc_div(a, b):
    """Integer division toward zero, as C does (Python's // floors)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q
