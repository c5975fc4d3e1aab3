# Minimal test runner for MicroPython (no pytest there): every test_* of the given modules.
import sys


def run(modules):
    passed = 0
    failed = 0
    for mod in modules:
        for name in sorted(dir(mod)):
            if not name.startswith("test_"):
                continue
            try:
                getattr(mod, name)()
                passed += 1
                print("PASS", mod.__name__, name)
            except Exception as e:  # noqa: BLE001 - a runner reports every failure
                failed += 1
                print("FAIL", mod.__name__, name, repr(e))
                if hasattr(sys, "print_exception"):
                    sys.print_exception(e)
    print("%d passed, %d failed" % (passed, failed))
    return failed
