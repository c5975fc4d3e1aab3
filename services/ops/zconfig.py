"""Small Zenoh config helpers for the deploy tools, on top of services.common.bus."""

import json

import zenoh


def credentials(user: str, password: str) -> tuple[str, str]:
    """--cfg items that log a session in with user/password authentication."""
    return (
        f"transport/auth/usrpwd/user:{json.dumps(user)}",
        f"transport/auth/usrpwd/password:{json.dumps(password)}",
    )


def listen_endpoints(conf: zenoh.Config, mode: str = "router") -> list[str]:
    """The endpoints a config listens on; zenoh's default is a per-mode table."""
    endpoints = json.loads(conf.get_json("listen/endpoints"))
    return endpoints.get(mode, []) if isinstance(endpoints, dict) else endpoints
