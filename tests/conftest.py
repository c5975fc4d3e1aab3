import os

os.environ.setdefault("RERUN_ANALYTICS", "false")  # no analytics from any test
