"""The one guard every vfkit HTTP and WebSocket server uses (docs/security.md)."""

from vfkit.web.guard import (
    LOOPBACK_NAMES,
    TOKEN_HEADER,
    TOKEN_PATH,
    Guard,
    check_bind,
    display_address,
    is_loopback,
    new_token,
    reachable_names,
    remote_warning,
    tokens_equal,
)
from vfkit.web.ws import ViserWriter, guarded, start_viser

__all__ = [
    "LOOPBACK_NAMES", "TOKEN_HEADER", "TOKEN_PATH", "Guard", "ViserWriter", "check_bind",
    "display_address", "guarded", "is_loopback", "new_token", "reachable_names", "remote_warning",
    "start_viser", "tokens_equal",
]
