import os

# Belt and braces: `make test` runs `rerun analytics disable` first; this covers a bare pytest.
os.environ.setdefault("RERUN_ANALYTICS", "false")


# Test tiers. `pytest -m unit` is the developer's fast loop (pure functions and Logic
# classes, no bus, no processes); `make test` runs every tier. A file not named here is
# `integration`: parts together (services on a Zenoh session, processes, routers, the CLI,
# the oracle and the report on whole scenarios).
TIERS = {
    "unit": {
        "test_airmt_exact",
        "test_docs",
        "test_layers",
        "test_locking",
        "test_model_airmt",
        "test_model_bench",
        "test_model_decider",
        "test_model_kinect",
        "test_model_locker",
        "test_model_messages",
        "test_model_ultrasonic",
        "test_readme",
        "test_referee_judge",
        "test_referee_scenario",
        "test_referee_sensors",
        "test_referee_world",
        "test_robot_description",
        "test_schemas",
        "test_serial_protocol",
        "test_smallstats",
        "test_statemachine_control",
        "test_statemachine_logic",
        "test_statemachine_tables",
    },
    "firmware": {
        "test_board_loop",
        "test_firmware_host",
        "test_firmware_micropython",
        "test_firmware_simavr",
    },
    "suite": {
        "test_paper_suite",
        "test_statemachine_sim",
        "test_tune",
    },
}


def tier_of(module_name: str) -> str:
    for tier, names in TIERS.items():
        if module_name in names:
            return tier
    return "integration"


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        item.add_marker(getattr(pytest.mark, tier_of(item.module.__name__.rpartition(".")[2])))
