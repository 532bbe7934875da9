"""Zenoh access-control rules (Zenoh's `access_control` config) for the server and its devices.

The rules are enforced by the Zenoh node the devices log in to: `exotwin serve` itself in
peer mode (the devices connect to its listener), or a `zenohd` router between sites. Each
logged-in user is a subject (Zenoh matches `usernames` against the user/password login of
the link), and everything not allowed is denied. Flows are seen from the enforcing node:
`ingress` is what a device sends to it, `egress` what it passes on to the device.

- the server's user may do everything under `exotwin/` (on a router; in peer mode the
  server is the enforcing node itself, and its own calls are not filtered);
- device X's user may publish X's state and acks, hold X's liveliness token, answer
  queries on X's info, and subscribe to X's commands; it is sent X's commands and the
  server's queries and subscriptions for X, nothing about any other device, no session
  events, no shadow estimates;
- a link with no login (not possible while the dictionary is set) matches no subject.

Zenoh compares a declaration's key expression with a rule's by inclusion: a subscription
on `exotwin/device/*/state` is not covered by a rule on `exotwin/device/X/state`, so the
server subscribes device by device (server/directory.py does).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from server.protocol import ROOT, ack_key, alive_key, command_key, info_key, state_key

ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


def _rule(rule_id: str, flow: str, messages: tuple[str, ...],
          key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "flows": [flow], "messages": list(messages),
            "permission": "allow", "key_exprs": key_exprs}


def device_rules(device_id: str) -> list[dict[str, Any]]:
    """What device `device_id`'s user may send and be sent (see the module docstring)."""
    r = f"device-{device_id}"
    return [
        _rule(f"{r}-telemetry", "ingress", ("put",),
              [state_key(device_id), ack_key(device_id)]),
        _rule(f"{r}-presence", "ingress", ("liveliness_token",), [alive_key(device_id)]),
        _rule(f"{r}-info", "ingress", ("declare_queryable", "reply"), [info_key(device_id)]),
        _rule(f"{r}-listens", "ingress", ("declare_subscriber",), [command_key(device_id)]),
        _rule(f"{r}-commands", "egress", ("put",), [command_key(device_id)]),
        _rule(f"{r}-asked", "egress", ("query",), [info_key(device_id)]),
        _rule(f"{r}-watched", "egress", ("declare_subscriber",),
              [state_key(device_id), ack_key(device_id)]),
        _rule(f"{r}-presence-asked", "egress",
              ("declare_liveliness_subscriber", "liveliness_query"), [alive_key(device_id)]),
    ]


def access_control(server_user: str, device_users: Mapping[str, str]) -> dict[str, Any]:
    """The `access_control` block: `server_user` may do everything under `exotwin/`, each
    user of `device_users` (user name -> device id) only its own device's part."""
    rules = [{"id": "server", "flows": ["ingress", "egress"], "messages": list(ALL_MESSAGES),
              "permission": "allow", "key_exprs": [f"{ROOT}/**"]}]
    subjects = [{"id": "server", "usernames": [server_user]}]
    policies = [{"id": "server", "subjects": ["server"], "rules": ["server"]}]
    for user, device_id in sorted(device_users.items()):
        own = device_rules(device_id)
        rules += own
        subjects.append({"id": f"device-{device_id}", "usernames": [user]})
        policies.append({"id": f"device-{device_id}", "subjects": [f"device-{device_id}"],
                         "rules": [rule["id"] for rule in own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
