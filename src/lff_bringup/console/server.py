"""The console's aiohttp server: one page, its static files, uPlot from the npm package ``make setup``
installs (``web/node_modules/uplot``; nothing is fetched at run time), and one WebSocket.

A source feeds a :class:`~lff_bringup.console.streams.Batcher`: :class:`LiveSource` (the ROS threads of
:mod:`lff_bringup.console.ros_io`) or :class:`~lff_bringup.console.replay.ReplaySource` (``--bag``). Every
``1 / batch_hz`` s the server packs what arrived into one binary frame and puts it into each client's
bounded :class:`~lff_bringup.console.protocol.ClientQueue`; a writer task per client sends it. Client
messages are checked (:mod:`lff_bringup.console.protocol`) before a job goes to the control thread.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from .protocol import (
    ClientError,
    ClientQueue,
    Request,
    check_value,
    parse_client_message,
)
from .ros_io import STATE_TOPICS, T_CHANNEL_STATS
from .streams import (
    CHANNEL_STATS_TYPE,
    MASTER,
    SLAVE,
    STREAM_TYPES,
    TARGET,
    Batcher,
    StreamDecoder,
    channel_summary,
)

__all__ = ["UPLOT_DIR", "WEB_DIR", "ConsoleServer", "ConsoleSetupError", "LiveSource"]

WEB_DIR = Path(__file__).resolve().parent / "web"
UPLOT_DIR = WEB_DIR / "node_modules" / "uplot" / "dist"
STATIC_FILES = {"console.js": "application/javascript", "console.css": "text/css", "index.html": "text/html"}
VENDOR_FILES = {"uPlot.iife.min.js": "application/javascript", "uPlot.min.css": "text/css"}


class ConsoleSetupError(RuntimeError):
    """The page's files are not installed (``make setup`` runs ``npm ci`` in the console's web/)."""


class LiveSource:
    """The running graph: the data thread's raw samples, decoded into the batcher; parameters and
    services through the control thread."""

    mode = "live"

    def __init__(self, ros_args: list[str], *, domain_id: int | None = None, timeout: float = 3.0,
                 tap: str | None = None) -> None:
        from .ros_io import ControlThread, StateReader

        self.decoder = StreamDecoder()
        self.data = StateReader(ros_args, domain_id=domain_id, tap=tap)
        self._deliver: Callable[[dict[str, Any]], None] = lambda m: None
        self.control = ControlThread(lambda m: self._deliver(m), ros_args, domain_id=domain_id, timeout=timeout)
        self.channel: dict[str, Any] = {}
        self.channel_t = math.nan
        # hooks of other ways in (the Foxglove bridge): every serialized sample as collect() drains it,
        # ``f(topic, type name, [bytes], header stamps [s] or None)``, and every control-thread message
        self.sample_listeners: list[Callable[[str, str, list[bytes], Any], None]] = []
        self.message_listeners: list[Callable[[dict[str, Any]], None]] = []

    @property
    def data_source(self) -> str:
        """Where the state samples come from: ``tap PATH`` (``lff-bringup --console``) or ``dds``."""
        return self.data.source

    def start(self, deliver: Callable[[dict[str, Any]], None]) -> None:
        listeners = self.message_listeners

        def fan_out(message: dict[str, Any]) -> None:
            deliver(message)
            for listener in list(listeners):
                listener(message)

        self._deliver = fan_out
        self.data.start()
        self.control.start()

    def stop(self) -> None:
        self.data.stop()
        self.control.stop()

    def collect(self, batcher: Batcher) -> None:
        rate = None
        for node, values in list(self.control.values.items()):
            if node.endswith("/master_controller"):
                rate = values.get("rate_hz")
        if isinstance(rate, (int, float)) and rate > 0:
            batcher.set_period(MASTER, 1.0 / rate)
        for stream in (MASTER, SLAVE, TARGET):
            msgs = self.data.drain(stream)
            if msgs:
                t, fields, text = self.decoder.decode(stream, msgs)
                batcher.add(stream, t, fields, text)
                for listener in self.sample_listeners:
                    listener(STATE_TOPICS[stream], STREAM_TYPES[stream], msgs, t)
        self.data.poll_estop()
        raw = self.data.channel_stats()
        if raw is not None:
            for listener in self.sample_listeners:
                listener(T_CHANNEL_STATS, CHANNEL_STATS_TYPE, [raw], None)
            try:
                self.channel = channel_summary(self.decoder.channel_stats(raw))
                self.channel_t = time.monotonic()
            except Exception as exc:  # noqa: BLE001 - a foreign ChannelStats definition
                self.channel = {"error": str(exc)}

    def status(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "estop_topic": self.data.estop_topic,
            "channel": self.channel,
            "channel_age_s": time.monotonic() - self.channel_t if math.isfinite(self.channel_t) else None,
            "nodes_present": sorted(self.control.descs),
        }

    def params_messages(self) -> list[dict[str, Any]]:
        return [self.control.params_message(n) for n in sorted(self.control.descs)]

    def request(self, req: Request) -> dict[str, Any] | None:
        """Check ``req`` and queue its job; an immediate answer (a refusal) or None."""
        if req.op == "set_param":
            node, name = req.args["node"], req.args["name"]
            descs = self.control.descs.get(node)
            if descs is None:
                raise ClientError(f"unknown node {node!r} (nodes: {', '.join(sorted(self.control.descs)) or 'none yet'})", req.id)
            desc = descs.get(name)
            if desc is None:
                raise ClientError(f"{node} has no parameter {name!r}", req.id)
            try:
                value = check_value(desc, req.args["value"])
            except ClientError as exc:
                return {"type": "result", "id": req.id, "op": req.op, "node": node, "name": name, "ok": False,
                        "value": self.control.values.get(node, {}).get(name), "message": str(exc)}
            args = {"node": node, "name": name, "value": value}
        elif req.op == "refresh_params":
            if req.args["node"] not in self.control.descs:
                raise ClientError(f"unknown node {req.args['node']!r}", req.id)
            args = dict(req.args)
        elif req.op in ("estop", "reset", "start"):
            args = {}
        elif req.op == "replay":
            raise ClientError("replay controls need --bag (this console shows the live graph)", req.id)
        else:
            raise ClientError(f"{req.op}: not handled here", req.id)
        if not self.control.submit(req.op, args, req.id):
            return {"type": "result", "id": req.id, "op": req.op, "ok": False, "message": "busy: too many requests queued"}
        return None


class _Client:
    def __init__(self, ws: web.WebSocketResponse, maxlen: int, peer: Any = None) -> None:
        self.ws = ws
        self.peer = peer
        self.queue = ClientQueue(maxlen)
        self.wake = asyncio.Event()
        self.reported_dropped = 0
        self.authed = False


class ConsoleServer:
    """``ConsoleServer(source, host=..., port=..., token=...)``; :meth:`run` serves until cancelled."""

    def __init__(self, source: Any, *, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 batch_hz: float = 30.0, queue_len: int = 60) -> None:
        if not (UPLOT_DIR / "uPlot.iife.min.js").is_file():
            raise ConsoleSetupError(f"uPlot is not installed ({UPLOT_DIR} missing): run `make setup` "
                                    f"(it runs `npm ci` in {WEB_DIR})")
        self.source = source
        self.host = host
        self.port = port
        self.token = token or None
        self.period = 1.0 / batch_hz
        self.queue_len = queue_len
        self.batcher = Batcher()
        self.clients: set[_Client] = set()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.frames = 0
        self.frame_bytes = 0
        self.tick_cpu_s = 0.0
        self.url = ""
        self.app = web.Application(client_max_size=64 * 1024)
        self.app.router.add_get("/", self._index)
        self.app.router.add_get("/static/{name}", self._static)
        self.app.router.add_get("/vendor/{name}", self._vendor)
        self.app.router.add_get("/ws", self._ws)
        self.app.router.add_get("/health", self._health)

    # -- http ------------------------------------------------------------------------------------------
    def _authorised(self, request: web.Request) -> bool:
        if self.token is None:
            return True
        given = request.query.get("token", "")
        return hmac.compare_digest(given.encode(), self.token.encode())

    async def _index(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            raise web.HTTPForbidden(text="lff-console: this console needs ?token=... (see the console's start-up message)")
        return web.FileResponse(WEB_DIR / "index.html", headers={"Cache-Control": "no-store"})

    async def _static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound()
        return web.FileResponse(WEB_DIR / name, headers={"Content-Type": STATIC_FILES[name], "Cache-Control": "no-store"})

    async def _vendor(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in VENDOR_FILES:
            raise web.HTTPNotFound()
        return web.FileResponse(UPLOT_DIR / name, headers={"Content-Type": VENDOR_FILES[name]})

    async def _health(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            raise web.HTTPForbidden()
        return web.json_response({
            "mode": self.source.mode, "source": getattr(self.source, "data_source", self.source.mode),
            "pid": os.getpid(), "frames": self.frames, "frame_bytes": self.frame_bytes,
            "tick_cpu_s": self.tick_cpu_s,
            "clients": [{"peer": list(c.peer or ()), "queued": len(c.queue), "queued_bytes": c.queue.bytes,
                         "dropped": c.queue.dropped}
                        for c in self.clients],
        })

    # -- websocket -------------------------------------------------------------------------------------
    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            raise web.HTTPForbidden(text="bad or missing token")
        ws = web.WebSocketResponse(heartbeat=5.0, max_msg_size=64 * 1024)
        await ws.prepare(request)
        client = _Client(ws, self.queue_len, request.transport.get_extra_info("peername") if request.transport else None)
        self.clients.add(client)
        writer = asyncio.ensure_future(self._writer(client))
        try:
            self._send(client, {"type": "hello", "mode": self.source.mode, "batch_hz": 1.0 / self.period,
                                "queue_len": self.queue_len, **getattr(self.source, "hello", dict)()})
            for msg in self.source.params_messages():
                self._send(client, msg)
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._on_text(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._send(client, {"type": "error", "id": None, "message": "binary client messages are not accepted"})
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(client)
            writer.cancel()
        return ws

    def _on_text(self, client: _Client, text: str) -> None:
        try:
            req = parse_client_message(text)
            answer = self.source.request(req)
        except ClientError as exc:
            answer = {"type": "error", "id": exc.request_id, "message": str(exc)}
        if answer is not None:
            self._send(client, answer)

    def _send(self, client: _Client, message: dict[str, Any]) -> None:
        client.queue.put(json.dumps(message, separators=(",", ":")))
        client.wake.set()

    def broadcast(self, message: dict[str, Any]) -> None:
        """From any thread: one JSON message to every client."""
        if self.loop is None:
            return
        text = json.dumps(message, separators=(",", ":"))

        def put() -> None:
            for c in list(self.clients):
                c.queue.put(text)
                c.wake.set()

        self.loop.call_soon_threadsafe(put)

    async def _writer(self, client: _Client) -> None:
        try:
            while not client.ws.closed:
                await client.wake.wait()
                client.wake.clear()
                while True:
                    frame = client.queue.get()
                    if frame is None:
                        break
                    if isinstance(frame, bytes):
                        await client.ws.send_bytes(frame)
                    else:
                        await client.ws.send_str(frame)
                if client.queue.dropped != client.reported_dropped:
                    client.reported_dropped = client.queue.dropped
                    client.queue.put(json.dumps({"type": "dropped", "batches": client.queue.dropped}))
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        except Exception:  # noqa: BLE001 - a client gone mid-send
            pass

    async def _ticker(self) -> None:
        next_t = time.monotonic()
        while True:
            next_t += self.period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > 1.0:  # fell behind (suspended): do not burst
                next_t = time.monotonic()
            c0 = time.thread_time()
            self.source.collect(self.batcher)
            with_status = self.batcher.seq % self.batcher.STATUS_EVERY == 0 or self.batcher.reset_pending
            frame = self.batcher.frame(self.source.status() if with_status else None)
            self.tick_cpu_s += time.thread_time() - c0
            self.frames += 1
            self.frame_bytes += len(frame)
            for c in list(self.clients):
                c.queue.put(frame)
                c.wake.set()

    async def start(self) -> web.AppRunner:
        self.loop = asyncio.get_running_loop()
        self.source.start(self.broadcast)
        runner = web.AppRunner(self.app, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port)
        await site.start()
        sockets = getattr(site._server, "sockets", None) or []  # noqa: SLF001 - the bound port (port 0)
        if sockets:
            self.port = sockets[0].getsockname()[1]
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        self.url = f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")
        self._tick_task = asyncio.ensure_future(self._ticker())
        return runner

    async def run(self, ready: Callable[[str], None] | None = None, stop: asyncio.Event | None = None) -> None:
        runner = await self.start()
        if ready is not None:
            ready(self.url)
        try:
            if stop is None:
                await asyncio.Event().wait()
            else:
                await stop.wait()
        finally:
            self._tick_task.cancel()
            for c in list(self.clients):
                await c.ws.close()
            await runner.cleanup()
            self.source.stop()
