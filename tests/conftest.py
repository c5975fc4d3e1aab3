import os

# Belt and braces: `make test` runs `rerun analytics disable` first; this covers a bare pytest.
os.environ.setdefault("RERUN_ANALYTICS", "false")
