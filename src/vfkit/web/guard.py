"""The one guard every vfkit HTTP and WebSocket server uses (docs/security.md).

A request is served only when all three hold:

- its ``Host`` header names this server (a loopback name, or an address the operator bound
  to with ``--allow-remote``) at the port it arrived on: a page of another site whose name
  was rebound to 127.0.0.1 (DNS rebinding) sends its own name and is refused;
- its ``Origin`` header, when it has one (a browser always sends one on a WebSocket and on a
  POST), is one of this run's own pages: a page of another site open in the same browser
  is refused;
- it carries this run's token (a random secret the command prints in its address), compared
  in constant time (``hmac.compare_digest``).

The token travels as ``?token=`` in a page's address, ``X-Vfkit-Token`` in the page's own
API requests, or a ``/t/TOKEN/`` prefix of the path (viser's page, whose client opens its
WebSocket at the page's path without its query).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import socket
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from vfkit.errors import ConfigError

#: the names of this machine's loopback interface a page may be opened at
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
#: the header the page's own API requests carry the token in
TOKEN_HEADER = "X-Vfkit-Token"
#: the path prefix that carries the token to viser's page and its WebSocket
TOKEN_PATH = "/t/"


def new_token() -> str:
    """A per-run secret: 32 random bytes, URL-safe base64 (43 characters)."""
    return secrets.token_urlsafe(32)


def tokens_equal(given: str | None, token: str) -> bool:
    """``given == token`` in constant time (``hmac.compare_digest``); None is never equal."""
    if not isinstance(given, str):
        return False
    try:
        return hmac.compare_digest(given.encode("utf-8"), token.encode("utf-8"))
    except UnicodeEncodeError:
        return False


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` listens on this machine only (127.0.0.0/8, ::1, localhost)."""
    h = host.strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def check_bind(
    host: str, *, allow_remote: bool, flag: str = "--host", grants: str = "drive the arms"
) -> None:
    """Refuse to listen beyond loopback unless the operator said so (``--allow-remote``);
    ``grants`` says what a client of the server can do."""
    if not is_loopback(host) and not allow_remote:
        raise ConfigError(
            flag, host,
            "a loopback address (127.0.0.1, localhost, ::1); to listen beyond this machine add "
            f"--allow-remote (anyone who can reach the address and has the printed token can "
            f"{grants}; docs/security.md)",
        )


def reachable_names(host: str) -> tuple[str, ...]:
    """The names a client may use to reach a server bound to ``host``: the loopback names,
    and for an address beyond loopback the address itself, or for a wildcard (0.0.0.0, ::)
    this machine's host name and its outgoing address."""
    names = list(LOOPBACK_NAMES)
    h = host.strip("[]").lower()
    if is_loopback(h):
        return tuple(names)
    extra: list[str] = []
    if h in ("0.0.0.0", "::", ""):
        extra += [socket.gethostname().lower(), socket.getfqdn().lower()]
        ip = outgoing_address()
        if ip:
            extra.append(ip)
    else:
        extra.append(h)
    for n in extra:
        n = f"[{n}]" if ":" in n and not n.startswith("[") else n
        if n and n not in names:
            names.append(n)
    return tuple(names)


def outgoing_address() -> str | None:
    """This machine's address on its default route (no packet is sent), or None."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: connect() on UDP only picks the route
            return str(s.getsockname()[0])
    except OSError:
        return None


def display_address(host: str) -> str:
    """The name to print in a server's address: the bound one, or for a wildcard the
    outgoing address (a browser cannot open 0.0.0.0 on another machine)."""
    h = host.strip("[]")
    if h in ("0.0.0.0", "::", ""):
        return outgoing_address() or socket.gethostname()
    return f"[{h}]" if ":" in h else h


def remote_warning(host: str, what: str) -> str | None:
    """The warning printed when ``what`` listens beyond this machine (None on loopback)."""
    if is_loopback(host):
        return None
    return (
        f"warning: {what} listens on {host}: anyone on this network who has the printed address "
        "with its token can use it (the token is the only lock; the traffic is not encrypted). "
        "Use the default 127.0.0.1 unless this network is yours alone (docs/security.md)."
    )


def token_from_query(target: str) -> str | None:
    """The ``token`` parameter of a request target (``/path?token=...``), or None."""
    try:
        vals = parse_qs(urlsplit(target).query, keep_blank_values=True).get("token")
    except ValueError:
        return None
    return vals[0] if vals and len(vals) == 1 else None


def split_token_path(path: str) -> tuple[str | None, str]:
    """``/t/TOKEN/rest`` -> (TOKEN, ``/rest``); another path -> (None, path)."""
    if not path.startswith(TOKEN_PATH):
        return None, path
    rest = path[len(TOKEN_PATH):]
    tok, sep, tail = rest.partition("/")
    tok = tok.partition("?")[0]
    return tok, "/" + tail if sep else "/" + rest[len(tok):]


@dataclass(frozen=True)
class Guard:
    """Who may use one server: its ``names`` (lowercase, IPv6 in brackets) at the port a
    request arrives on, pages of ``origin_ports`` (None: the same port) at those names, and
    the run's ``token``."""

    token: str
    names: tuple[str, ...] = LOOPBACK_NAMES
    origin_ports: tuple[int, ...] | None = None
    #: other pages allowed (exact ``Origin`` values, e.g. Foxglove's web app)
    extra_origins: tuple[str, ...] = ()

    @classmethod
    def for_host(cls, host: str, *, token: str, origin_ports: tuple[int, ...] | None = None,
                 extra_origins: tuple[str, ...] = ()) -> Guard:
        return cls(token=token, names=reachable_names(host), origin_ports=origin_ports,
                   extra_origins=extra_origins)

    def host_ok(self, header: str | None, port: int) -> bool:
        if not isinstance(header, str):
            return False
        h = header.strip().lower()
        return any(h == f"{n}:{port}" for n in self.names) or (port == 80 and h in self.names)

    def origin_ok(self, header: str | None, port: int) -> bool:
        """No ``Origin`` (not a browser, or a browser's same-origin GET) passes; any other
        value must be one of this run's pages (``null``, a sandboxed or file page, fails)."""
        if header is None:
            return True
        o = header.strip().lower()
        if o in self.extra_origins:
            return True
        ports = self.origin_ports if self.origin_ports is not None else (port,)
        return any(o == f"http://{n}:{p}" for n in self.names for p in ports)

    def refuse(self, *, host: str | None, origin: str | None, token: str | None, port: int) -> str | None:
        """Why a request is refused (one line), or None when it is served."""
        if not self.host_ok(host, port):
            return f"refused: Host {host!r} is not this server (open the address vfkit printed)"
        if not self.origin_ok(origin, port):
            return f"refused: Origin {origin!r} is not this server's page"
        if token is None:
            return "refused: no token (open the whole address vfkit printed: it holds the token)"
        if not tokens_equal(token, self.token):
            return "refused: wrong token (open the whole address vfkit printed: it holds the token)"
        return None
