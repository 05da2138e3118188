"""A small ArduPilot-faithful peer for the bridge tests (the other side of the protocols).

``ApMissionServer`` ports ``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` (upstream
@018d33dc) rule by rule: MISSION_REQUEST (not _INT) during uploads, re-request after 1 s,
OPERATION_CANCELLED after 8 s without an accepted item, INVALID_SEQUENCE NACKs that keep
state, DENIED for a second uploader, NO_SPACE, truncate-on-count, ERROR for items while not
receiving, seq 0 read back as home. ``simulate`` runs a client machine against it on a fake
clock with per-direction loss and latency (pure, no sockets). ``PeerVehicle`` serves it plus
HEARTBEAT / COMMAND_ACK / PARAM_VALUE over a real TCP or UDP socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools

import numpy as np

from autopilot_bridge.codec import MavCodec, item_to_msg, message, msg_to_item
from autopilot_bridge.types import MissionItem, MissionResult

HOME = MissionItem(seq=0, command=16, frame=0, x=-35.3632621, y=149.1652374, z=584.0)


class ApMissionServer:
    """ArduPilot's mission item protocol server for one mission type (sans-I/O)."""

    def __init__(self, *, sysid: int = 1, compid: int = 1, max_items: int = 700,
                 mission_type: int = 0, time_scale: float = 1.0):
        self.sysid, self.compid = sysid, compid
        self.max_items = max_items
        self.mission_type = mission_type
        self.scale = time_scale                   # sim seconds per client second (speedup)
        self.items: list[MissionItem] = [HOME] if mission_type == 0 else []
        self.receiving = False
        self.request_i = self.request_last = 0
        self.dest: tuple[int, int] | None = None
        self.t_receive = self.t_request = 0.0
        self.log: list[str] = []
        self.reject_seq: int | None = None        # make item N fail validation
        self.reject_result = MissionResult.INVALID_PARAM1
        self.armed_running = False

    def _ack(self, to: tuple[int, int], result: int):
        self.log.append(f"ack {MissionResult(result).name}")
        return message("MISSION_ACK", target_system=to[0], target_component=to[1], type=result,
                       mission_type=self.mission_type)

    def _request(self, now: float):
        self.t_request = now
        assert self.dest is not None
        return message("MISSION_REQUEST", target_system=self.dest[0],
                       target_component=self.dest[1], seq=self.request_i,
                       mission_type=self.mission_type)

    def handle(self, msg, now: float) -> list:
        """Handle one message from a GCS at client time ``now``."""
        if int(getattr(msg, "mission_type", 0)) != self.mission_type:
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        now *= self.scale
        t = msg.get_type()
        if t == "MISSION_COUNT":
            return self._count(msg, src, now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(msg, src, now)
        if t == "MISSION_REQUEST_LIST":
            if self.receiving:
                return [self._ack(src, MissionResult.DENIED)]
            return [message("MISSION_COUNT", target_system=src[0], target_component=src[1],
                            count=len(self.items), mission_type=self.mission_type)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._get(msg, src)
        if t == "MISSION_CLEAR_ALL":
            ok = not self.receiving and not self.armed_running
            if ok:
                self.items = self.items[:1] if self.mission_type == 0 else []
            return [self._ack(src, MissionResult.ACCEPTED if ok else MissionResult.ERROR)]
        return []

    def _count(self, msg, src, now):
        if self.receiving and src != self.dest:
            return [self._ack(src, MissionResult.DENIED)]
        if msg.count > self.max_items:
            return [self._ack(src, MissionResult.NO_SPACE)]
        keep = 1 if self.mission_type == 0 else 0
        self.items = self.items[:max(keep, min(len(self.items), msg.count))]
        if msg.count == 0:
            return [self._ack(src, MissionResult.ACCEPTED)]
        self.receiving, self.dest = True, src
        self.request_i, self.request_last = 0, msg.count - 1
        self.t_receive = now
        return [self._request(now)]

    def _item(self, msg, src, now):
        if not self.receiving:
            return [self._ack(src, MissionResult.ERROR)]
        if msg.seq != self.request_i:
            return [self._ack(src, MissionResult.INVALID_SEQUENCE)]
        if src != self.dest:
            return [self._ack(src, MissionResult.DENIED)]
        item = msg_to_item(msg)
        if msg.seq == self.reject_seq:
            self.receiving = False
            return [self._ack(src, self.reject_result)]
        if msg.seq < len(self.items):
            self.items[msg.seq] = item
        else:
            self.items.append(item)
        self.t_receive = now
        self.request_i += 1
        if self.request_i > self.request_last:
            self.receiving = False
            return [self._ack(src, MissionResult.ACCEPTED)]
        return [self._request(now)]

    def _get(self, msg, src):
        if self.receiving:
            return [self._ack(src, MissionResult.DENIED)]
        if msg.seq >= len(self.items):
            return [message("MISSION_COUNT", target_system=src[0], target_component=src[1],
                            count=len(self.items), mission_type=self.mission_type),
                    self._ack(src, MissionResult.ERROR)]
        it = HOME if (msg.seq == 0 and self.mission_type == 0) else self.items[msg.seq]
        out = item_to_msg(it, src[0], src[1])
        out.mission_type = self.mission_type
        return [out]

    def update(self, now: float) -> list:
        """ArduPilot's ``update()``: re-request after 1 s, cancel after 8 s (sim time)."""
        now *= self.scale
        if not self.receiving:
            return []
        assert self.dest is not None
        if now - self.t_receive > 8.0:
            self.receiving = False
            return [self._ack(self.dest, MissionResult.OPERATION_CANCELLED)]
        if now - self.t_request > 1.0:
            return [self._request(now)]
        return []


def simulate(machine, server: ApMissionServer, *, loss: float = 0.0, latency_s: float = 0.002,
             rng: int = 0, max_time_s: float = 120.0, tick_s: float = 0.01,
             tamper=None) -> dict:
    """Run ``machine`` against ``server`` on a fake clock through a lossy, delayed channel.

    Every message is really encoded and decoded (``MavCodec``). ``tamper(msg, direction)``
    may return a list of messages to deliver instead (duplicates, drops, reorders).
    Returns counters; the machine holds the outcome.
    """
    gen = np.random.default_rng(rng)
    gcs, ap = MavCodec(255, 190), MavCodec(server.sysid, server.compid)
    queue: list = []
    order = itertools.count()
    stats = {"to_vehicle": 0, "to_gcs": 0, "lost": 0, "t_end": 0.0}

    def post(msgs, now, direction):
        for m in msgs:
            for m2 in (tamper(m, direction) if tamper else [m]):
                if gen.random() < loss:
                    stats["lost"] += 1
                    continue
                stats[direction] += 1
                codec_tx, codec_rx = (gcs, ap) if direction == "to_vehicle" else (ap, gcs)
                decoded = codec_rx.feed(codec_tx.encode(m2))
                for d in decoded:
                    heapq.heappush(queue, (now + latency_s, next(order), direction, d))

    now = 0.0
    post(machine.start(now), now, "to_vehicle")
    next_tick = tick_s
    while not machine.done and now < max_time_s:
        t_evt = queue[0][0] if queue else float("inf")
        now = min(t_evt, next_tick, max(machine.deadline, now))
        if queue and queue[0][0] <= now:
            _, _, direction, m = heapq.heappop(queue)
            if direction == "to_vehicle":
                post(server.handle(m, now), now, "to_gcs")
            else:
                post(machine.step(m, now), now, "to_vehicle")
            continue
        if now >= next_tick:
            post(server.update(now), now, "to_gcs")
            next_tick = now + tick_s
        post(machine.step(None, now), now, "to_vehicle")
    stats["t_end"] = now
    return stats


class PeerVehicle:
    """A vehicle peer on a real socket: HEARTBEAT, COMMAND_ACK, PARAM_*, missions.

    ``await peer.serve_tcp()`` returns the port; ``serve_udp()`` binds a UDP port and answers
    whoever talks to it.
    """

    def __init__(self, *, sysid: int = 1, mav_type: int = 2, custom_mode: int = 0,
                 command_results: dict[int, int] | None = None, loss: float = 0.0,
                 rng: int = 0, heartbeat_s: float = 0.2):
        self.sysid, self.mav_type, self.custom_mode = sysid, mav_type, custom_mode
        self.armed = False
        self.codec = MavCodec(sysid, 1)
        self.mission = ApMissionServer(sysid=sysid)
        self.params: dict[str, tuple[float, int]] = {"WP_RADIUS": (2.0, 9), "CAM1_TYPE": (0, 2)}
        self.command_results = command_results or {}
        self.commands: list = []
        self.loss = loss
        self.gen = np.random.default_rng(rng)
        self.heartbeat_s = heartbeat_s
        self._writers: list = []
        self._udp = None
        self._udp_peers: set = set()
        self._tasks: list[asyncio.Task] = []
        self._server = None
        self.received_types: list[str] = []
        self.gcs_heartbeats = 0
        self.mission_current = 0

    def _loop_time(self) -> float:
        return asyncio.get_running_loop().time()

    def _emit(self, msgs) -> None:
        for m in msgs:
            if self.gen.random() < self.loss:
                continue
            data = self.codec.encode(m)
            for w in list(self._writers):
                with contextlib.suppress(Exception):
                    w.write(data)
            if self._udp is not None:
                for addr in self._udp_peers:
                    self._udp.sendto(data, addr)

    def heartbeat(self):
        return message("HEARTBEAT", type=self.mav_type, autopilot=3,
                       base_mode=1 | (128 if self.armed else 0), custom_mode=self.custom_mode,
                       system_status=4, mavlink_version=3)

    def handle(self, m) -> list:
        if self.gen.random() < self.loss:
            return []
        t = m.get_type()
        if getattr(m, "target_system", 0) not in (0, self.sysid):
            return []                                # routed to another vehicle
        self.received_types.append(t)
        now = self._loop_time()
        if t == "HEARTBEAT":
            self.gcs_heartbeats += 1
            return []
        if t.startswith("MISSION_") and t != "MISSION_SET_CURRENT":
            return self.mission.handle(m, now)
        if t == "MISSION_SET_CURRENT":
            self.mission_current = m.seq
            return [message("MISSION_CURRENT", seq=m.seq, total=len(self.mission.items) - 1)]
        if t == "COMMAND_LONG":
            return self._command(m)
        if t in ("PARAM_REQUEST_READ", "PARAM_SET"):
            return self._param(m)
        if t == "SET_MODE":
            self.custom_mode = m.custom_mode
            return [self.heartbeat()]
        return []

    def _command(self, m) -> list:
        self.commands.append((m.command, m.param1, m.param2, m.confirmation))
        result = self.command_results.get(m.command, 0)
        if result == -1:            # silent: never ACK
            return []
        if result == 0 and m.command == 176:
            self.custom_mode = int(m.param2)
        if result == 0 and m.command == 400:
            self.armed = m.param1 == 1
        ack = message("COMMAND_ACK", command=m.command, result=result,
                      target_system=m.get_srcSystem(), target_component=m.get_srcComponent())
        return [ack, self.heartbeat()] if result == 0 else [ack]

    def _param(self, m) -> list:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        name = name.rstrip("\x00")
        if name not in self.params:
            return []
        if m.get_type() == "PARAM_SET":
            ptype = self.params[name][1]
            self.params[name] = (float(m.param_value), ptype)
        value, ptype = self.params[name]
        return [message("PARAM_VALUE", param_id=name.encode(), param_value=value,
                        param_type=ptype, param_count=len(self.params), param_index=0)]

    async def _ticker(self) -> None:
        next_hb = 0.0
        while True:
            now = self._loop_time()
            out = self.mission.update(now)
            if now >= next_hb:
                out.append(self.heartbeat())
                next_hb = now + self.heartbeat_s
            self._emit(out)
            await asyncio.sleep(0.01)

    async def _client(self, reader, writer) -> None:
        self._writers.append(writer)
        codec = MavCodec(self.sysid, 1)
        try:
            while data := await reader.read(65536):
                for m in codec.feed(data):
                    self._emit(self.handle(m))
        except ConnectionError:
            pass
        finally:
            self._writers.remove(writer)
            writer.close()

    async def serve_tcp(self) -> int:
        self._server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        self._tasks.append(asyncio.create_task(self._ticker(), name="peer.ticker"))
        return self._server.sockets[0].getsockname()[1]

    async def serve_udp(self, port: int = 0) -> int:
        peer = self
        codec = MavCodec(self.sysid, 1)

        class P(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                peer._udp_peers.add(addr)
                for m in codec.feed(data):
                    peer._emit(peer.handle(m))

        loop = asyncio.get_running_loop()
        self._udp, _ = await loop.create_datagram_endpoint(P, local_addr=("127.0.0.1", port))
        self._tasks.append(asyncio.create_task(self._ticker(), name="peer.ticker"))
        return self._udp.get_extra_info("sockname")[1]

    async def send_to(self, addr: tuple[str, int]) -> None:
        """UDP: start talking to a GCS listening at ``addr`` (for udpin tests)."""
        self._udp_peers.add(addr)

    async def close_clients(self) -> None:
        for w in list(self._writers):
            w.close()

    async def aclose(self) -> None:
        for t in self._tasks:
            t.cancel()
        await self.close_clients()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        if self._udp is not None:
            self._udp.close()


async def _serve_forever(port: int, mav_type: int) -> None:  # pragma: no cover - manual use
    peer = PeerVehicle(mav_type=mav_type)
    peer._server = await asyncio.start_server(peer._client, "127.0.0.1", port)
    peer._tasks.append(asyncio.create_task(peer._ticker()))
    await asyncio.Event().wait()


if __name__ == "__main__":  # pragma: no cover - ``python -m tests.bridge.ap_peer PORT``
    import sys
    asyncio.run(_serve_forever(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 2))
