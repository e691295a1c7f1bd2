"""The guard (``vfkit.web.guard``) on a ``websockets`` server's opening handshake, and on
viser's server, which checks no origin.

viser serves its page and its WebSocket from one ``websockets`` server whose
``process_request`` is a closure of its own; ``start_viser`` wraps it while the server is
built (``websockets.asyncio.server.serve`` is replaced for that call only, under a lock),
so the guard is in place before the first connection is accepted. The wrapper strips the
``/t/TOKEN`` prefix before viser's file server sees the path.
"""

from __future__ import annotations

import http
import threading
from collections.abc import Callable
from typing import Any

from vfkit.web.guard import Guard, split_token_path, token_from_query

_VISER_LOCK = threading.Lock()


def _one(headers: Any, name: str) -> str | None:
    """The header's value when it is there exactly once, else None (two Host headers are
    as good as none)."""
    vals = headers.get_all(name)
    return str(vals[0]) if len(vals) == 1 else None


def _origin(headers: Any) -> str | None:
    vals = headers.get_all("Origin")
    if not vals:
        return None
    return str(vals[0]) if len(vals) == 1 else "(several Origin headers)"


def request_refusal(guard: Guard, connection: Any, request: Any) -> tuple[str | None, str]:
    """Why a handshake (or viser's HTTP request) is refused, or None; and the path without
    its ``/t/TOKEN`` prefix."""
    tok, path = split_token_path(request.path)
    if tok is None:
        tok = token_from_query(request.path)
    try:
        port = int(connection.local_address[1])
    except (AttributeError, TypeError, IndexError, ValueError):
        return "refused: no local address", path
    why = guard.refuse(host=_one(request.headers, "Host"), origin=_origin(request.headers), token=tok,
                       port=port)
    return why, path


def guarded(guard: Guard, inner: Callable[..., Any] | None = None) -> Callable[..., Any]:
    """A ``process_request`` for a ``websockets`` server (asyncio or sync): 403 with the
    reason unless the guard passes, else ``inner`` (if any) with the path's token prefix
    stripped."""

    def process_request(connection: Any, request: Any) -> Any:
        why, path = request_refusal(guard, connection, request)
        if why is not None:
            return connection.respond(http.HTTPStatus.FORBIDDEN, why + "\n")
        if inner is None:
            return None
        request.path = path
        return inner(connection, request)

    return process_request


def start_viser(guard: Guard, **kwargs: Any) -> Any:
    """A ``viser.ViserServer(**kwargs)`` whose every HTTP request and WebSocket handshake
    passes ``guard`` first. viser's boxed banner (its address without the token, printed
    even when not ``verbose``) is left out: the command prints the address to open."""
    import rich
    import viser
    import websockets.asyncio.server as wss

    original = wss.serve
    rich_print = rich.print

    def no_banner(*args: Any, **kw: Any) -> None:
        if args and type(args[0]).__name__ == "Panel":
            return
        rich_print(*args, **kw)

    class _GuardedServe(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kw: Any) -> None:
            kw["process_request"] = guarded(guard, kw.get("process_request"))
            super().__init__(*args, **kw)

    with _VISER_LOCK:
        wss.serve = _GuardedServe  # type: ignore[misc]
        rich.print = no_banner
        try:
            server = viser.ViserServer(**kwargs)
        finally:
            wss.serve = original  # type: ignore[misc]
            rich.print = rich_print
    return server


#: the message types a viewer of a viser page may send to the server's handlers: none that
#: change anything (GUI values and buttons, transform handles, clicks, uploads, a share link)
_WRITES = (
    "GuiUpdateMessage", "GuiButtonHoldMessage", "GuiFormSubmitMessage", "GuiFormDirtyMessage",
    "FileTransferStartUpload", "FileTransferPart", "CommandTriggerMessage",
    "TransformControlsUpdateMessage", "TransformControlsDragStartMessage",
    "TransformControlsDragEndMessage", "SceneNodeDragMessage", "SceneNodeClickMessage",
    "ScenePointerMessage",
)
#: never served, to any client: a share link opens the server to the internet
_NEVER = ("ShareUrlRequest", "ShareUrlDisconnect")


class ViserWriter:
    """One writer on a viser server: the controlling client (the first connected, then the
    oldest still connected; or none, ``policy="none"``) is the only one whose writes reach
    the server's handlers; every other client is a viewer and is told so once (with
    ``"none"``, the study's 3D views, nothing is said: they are views by design). Buttons in
    ``view_only`` (camera moves of the pressing client) work for every client."""

    def __init__(self, server: Any, *, policy: str = "first", on_viewer: Callable[[Any], None] | None = None,
                 ) -> None:
        self.server = server
        self.policy = policy
        self.view_only: set[str] = set()
        self.writer: int | None = None
        self.refused = 0
        self._told: set[int] = set()
        self._lock = threading.Lock()
        self._on_viewer = on_viewer
        ws = server._websock_server
        self._dispatch = ws._handle_incoming_message
        ws._handle_incoming_message = self._filtered
        server.on_client_connect(self._connected)
        server.on_client_disconnect(self._gone)

    def _connected(self, client: Any) -> None:
        with self._lock:
            if self.policy == "first" and self.writer is None:
                self.writer = int(client.client_id)
                return
        self._tell(client)

    def _gone(self, client: Any) -> None:
        with self._lock:
            self._told.discard(int(client.client_id))
            if self.writer != int(client.client_id):
                return
            self.writer = None
            rest = sorted(self.server.get_clients())
            rest = [c for c in rest if c != int(client.client_id)]
            if self.policy == "first" and rest:
                self.writer = rest[0]
        if self.writer is not None:
            new = self.server.get_clients().get(self.writer)
            if new is not None:
                new.add_notification("You control the demo", "The controlling tab was closed.",
                                     auto_close_seconds=5.0)

    def _tell(self, client: Any) -> None:
        cid = int(client.client_id)
        if cid in self._told or self.policy == "none":  # "none": every page views, by design
            return
        self._told.add(cid)
        if self._on_viewer is not None:
            self._on_viewer(client)
        else:
            client.add_notification(
                "This tab is a viewer",
                "Another tab controls the demo: what you change here is not applied. "
                "Close the other tab to take control.", with_close_button=True)

    def allowed(self, client_id: int, message: Any) -> bool:
        name = type(message).__name__
        if name in _NEVER:
            return False
        if name not in _WRITES:
            return True
        if name == "GuiUpdateMessage" and getattr(message, "uuid", None) in self.view_only:
            return True
        return self.writer is not None and int(client_id) == self.writer

    async def _filtered(self, client_id: Any, message: Any) -> None:
        if self.allowed(client_id, message):
            await self._dispatch(client_id, message)
            return
        self.refused += 1
        client = self.server.get_clients().get(int(client_id))
        if client is not None and type(message).__name__ not in _NEVER:
            self._tell(client)
