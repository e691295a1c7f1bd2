"""The guard in front of a WebSocket server that has none (the Foxglove SDK's).

The SDK's server checks neither Origin nor a token. It is started on 127.0.0.1 at a free
port with a TLS certificate made for this run only (``self_signed``): a browser cannot open
it (``ws://`` is refused, and ``wss://`` fails on a certificate no browser trusts), so a
foreign page cannot reach it. In front of it, on the address the operator asked for, a small
process of its own (``GuardedProxy``; its own GIL, so the control loop's process does not
forward frames) accepts only handshakes the run's guard passes (``vfkit.web.guard``) and
relays frames both ways, text as text and binary as binary, to the SDK's server over TLS
pinned to that certificate.
"""

from __future__ import annotations

import threading
from typing import Any

from vfkit.errors import ConfigError
from vfkit.procs import bind_to_parent, stop_child
from vfkit.web.ws import guarded

#: the WebSocket subprotocols relayed (the Foxglove SDK's)
FOXGLOVE_SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


def self_signed() -> tuple[bytes, bytes]:
    """A certificate for 127.0.0.1 valid for 30 days and its private key (PEM, PKCS#8),
    made now and kept in memory only."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "vfkit run")])
    now = datetime.datetime.now(datetime.UTC)
    san = x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=30)).add_extension(san, critical=False)
            .sign(key, hashes.SHA256()))
    return (cert.public_bytes(serialization.Encoding.PEM),
            key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                              serialization.NoEncryption()))


def proxy_main(host: str, port: int, upstream_port: int, cert_pem: bytes, guard: Any, conn: Any,
               parent_pid: int | None = None) -> None:
    """The proxy process: listen on ``host:port``, relay to ``wss://127.0.0.1:upstream_port``;
    sends ``("ready", port)`` (or ``("error", why)``) once, ends on a message or a closed pipe."""
    import asyncio
    import signal
    import ssl

    import websockets
    from websockets.asyncio.server import serve

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's
    if parent_pid is not None:
        bind_to_parent(parent_pid)
    tls = ssl.create_default_context(cadata=cert_pem.decode())

    async def relay(client: Any) -> None:
        try:
            async with websockets.connect(
                f"wss://127.0.0.1:{upstream_port}", ssl=tls, compression=None, max_size=None,
                subprotocols=[client.subprotocol] if client.subprotocol else None,  # type: ignore[list-item]
            ) as up:
                async def pump(a: Any, b: Any) -> None:
                    async for m in a:
                        await b.send(m)

                tasks = [asyncio.ensure_future(pump(client, up)), asyncio.ensure_future(pump(up, client))]
                _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for t in pending:
                    t.cancel()
        except (OSError, websockets.exceptions.WebSocketException):
            return

    async def main() -> None:
        try:
            server = await serve(relay, host.strip("[]"), port, process_request=guarded(guard),
                                 subprotocols=list(FOXGLOVE_SUBPROTOCOLS), compression=None,  # type: ignore[arg-type]
                                 max_size=1 << 20)
        except OSError as exc:
            conn.send(("error", str(exc)))
            return
        conn.send(("ready", int(next(iter(server.sockets)).getsockname()[1])))
        loop = asyncio.get_running_loop()
        stop = loop.create_future()
        def watch() -> None:
            _wait(conn)
            loop.call_soon_threadsafe(stop.set_result, None)

        threading.Thread(target=watch, daemon=True).start()
        await stop
        server.close()

    asyncio.run(main())


def _wait(conn: Any) -> None:
    try:
        conn.recv()
    except (EOFError, OSError):
        pass


class GuardedProxy:
    """The proxy process (see the module docstring): ``port`` is where it listens."""

    def __init__(self, *, host: str, port: int, upstream_port: int, cert_pem: bytes, guard: Any) -> None:
        import multiprocessing as mp
        import os

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=proxy_main, args=(host, port, upstream_port, cert_pem, guard, child,
                                                         os.getpid()), name="vfkit-ws-guard", daemon=True)
        self.proc.start()
        child.close()
        msg: Any = ("error", "it did not start")
        try:
            if self._conn.poll(60.0):
                msg = self._conn.recv()
        except (EOFError, OSError):
            pass
        if msg[0] != "ready":
            self.stop()
            raise ConfigError("--foxglove", port, f"a free TCP port on {host} ({msg[1]})")
        self.port = int(msg[1])

    def stop(self) -> None:
        stop_child(self.proc, self._conn)
