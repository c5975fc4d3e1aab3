"""A Zenoh session config for deploy tools, shaped like services.common.bus.open_session.

Kept here until the shared bus helper lands; the monitor and the tests build sessions with it.
"""

import json

import zenoh

NO_SCOUTING = (("scouting/multicast/enabled", "false"), ("scouting/gossip/enabled", "false"))


def parse_cfg(item: str) -> tuple[str, str]:
    """'KEY:JSON5' -> (KEY, JSON5); the value may itself hold colons (endpoints do)."""
    key, sep, value = item.partition(":")
    if not sep or not key:
        raise ValueError(f"--cfg wants KEY:JSON5, got {item!r}")
    return key, value


def credentials(user: str, password: str) -> tuple[str, str]:
    """--cfg items that log a session in with user/password authentication."""
    return (
        f"transport/auth/usrpwd/user:{json.dumps(user)}",
        f"transport/auth/usrpwd/password:{json.dumps(password)}",
    )


def session_config(config=None, *, mode=None, connect=(), listen=(), cfg=()) -> zenoh.Config:
    """A file (or defaults), then mode, endpoints and KEY:JSON5 items; scouting always off."""
    conf = zenoh.Config.from_file(str(config)) if config else zenoh.Config()
    if mode:
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    for item in cfg:
        conf.insert_json5(*parse_cfg(item))
    for key, value in NO_SCOUTING:
        conf.insert_json5(key, value)
    return conf


def listen_endpoints(conf: zenoh.Config, mode: str = "router") -> list[str]:
    """The endpoints a config listens on; the default is a per-mode table."""
    endpoints = json.loads(conf.get_json("listen/endpoints"))
    return endpoints.get(mode, []) if isinstance(endpoints, dict) else endpoints
