"""Which names a server answers to and which pages may use it: the pure checks
that the API's door (`server.api.guard`) and the 3D viewers' door
(`server.view.door`) share. No web framework here: strings in, truth out.

- A Host (`name[:port]`) is allowed if its name is a loopback name or one of
  the server's own names (the address it listens on, each `--allow-host`):
  a page that rebinds attacker.example to 127.0.0.1 still sends
  `Host: attacker.example`.
- An Origin is the page's own server (its `host:port` is the request's Host)
  or one of `--allow-origin`'s; `null` (a sandboxed page, a file) is none."""

from __future__ import annotations

from collections.abc import Iterable
from urllib.parse import urlsplit

from server.settings import is_loopback

#: addresses that mean "every interface": no client names the server by them
ANY_ADDRESS = frozenset({"", "0.0.0.0", "::"})


def hostname(netloc: str) -> str:
    """`host[:port]` (or `[v6]:port`) -> host, lower case."""
    netloc = netloc.strip().lower()
    if netloc.startswith("["):
        return netloc[1:netloc.index("]")] if "]" in netloc else netloc
    return netloc.rsplit(":", 1)[0] if netloc.count(":") == 1 else netloc


def own_names(*hosts: str) -> frozenset[str]:
    """The names a server listening on these addresses (and told these --allow-host
    names) answers to besides the loopback ones."""
    return frozenset(hostname(h) for h in hosts) - ANY_ADDRESS


def host_allowed(host: str, names: Iterable[str]) -> bool:
    """Whether a Host header names this server: a loopback name, or one of `names`."""
    name = hostname(host)
    return bool(name) and (is_loopback(name) or name in names)


def same_origin(origin: str, host: str, allow_origins: Iterable[str] = ()) -> bool:
    """Whether a page of `origin` is this server's own (reached as `host`) or one allowed."""
    o = urlsplit(origin)
    if not o.netloc:
        return False  # "null" (a sandboxed page or a file)
    return o.netloc.lower() == host.strip().lower() or o.netloc.lower() in allow_origins
