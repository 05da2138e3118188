"""Benchmark: two vehicles on two links vs on ONE link through ``python -m sitl router``; router throughput.

Part 1: a ``python -m sitl`` copter (sysid 1) and rover (sysid 2); both missions (``--items`` each)
uploaded and verified at once, (a) over two direct TCP links, (b) over one TCP link to the router,
(c) over one ``udpin:`` link the router sends to, (b) and (c) shared by two users through a
LinkPool. Prints wall seconds per case and whether both missions read back intact.

Part 2: the router alone, in this process over loopback TCP: ``--frames`` COMMAND_LONG frames
targeted at one of two vehicle sockets, sent in one burst by a client; frames per second
forwarded, and that none reached the other vehicle.

    python bench/multi_vehicle.py                    # both parts
    python bench/multi_vehicle.py --items 300 --frames 20000
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import pathlib
import socket
import sys
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from autopilot_bridge import LinkPool, connect, items_equal  # noqa: E402
from sitl.frames import FrameSplitter  # noqa: E402
from sitl.router import Router, parse_endpoint  # noqa: E402
from tests.bridge.conftest import make_items  # noqa: E402
from tests.helpers.router_proc import start_router  # noqa: E402
from tests.helpers.sitl_proc import start_sitl  # noqa: E402


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _load(vehicle, items) -> bool:
    await vehicle.upload_mission(items)
    got = await vehicle.download_mission()
    return len(got) == len(items) and all(items_equal(a, b) for a, b in zip(items, got))


async def _two_links(urls, missions) -> bool:
    async with await connect(urls[0]) as la, await connect(urls[1]) as lb:
        va, vb = await la.wait_vehicle(1, timeout=20), await lb.wait_vehicle(2, timeout=20)
        return all(await asyncio.gather(_load(va, missions[0]), _load(vb, missions[1])))


async def _one_link(url, missions) -> bool:
    pool = LinkPool()

    async def user(sysid: int, items) -> bool:
        async with pool.acquire(url) as link:
            return await _load(await link.wait_vehicle(sysid, timeout=20), items)
    return all(await asyncio.gather(user(1, missions[0]), user(2, missions[1])))


async def _timed(coro) -> tuple[float, bool]:
    t0 = time.perf_counter()
    ok = await coro
    return time.perf_counter() - t0, ok


def part1(n_items: int) -> None:
    missions = (make_items(n_items), make_items(n_items, lat0=-35.35))
    with start_sitl("copter", extra=["--gps-warmup", "0"]) as cop, \
            start_sitl("rover", extra=["--sysid", "2", "--gps-warmup", "0"]) as rov:
        time.sleep(4.0)                                       # past both start-ups
        print(f"two vehicles, {n_items} items each, uploaded + verified at once:")
        s, ok = asyncio.run(_timed(_two_links((cop.url, rov.url), missions)))
        print(f"  two TCP links            {s:6.2f} s  intact {ok}")
        with start_router("--listen", "tcp:127.0.0.1:0", "--to", cop.url, "--to", rov.url) as r:
            s, ok = asyncio.run(_timed(_one_link(r.listening[0], missions)))
        print(f"  one TCP link + router    {s:6.2f} s  intact {ok}")
        port = _free_udp_port()
        with start_router("--to", f"udp:127.0.0.1:{port}", "--to", cop.url, "--to", rov.url):
            s, ok = asyncio.run(_timed(_one_link(f"udpin:127.0.0.1:{port}", missions)))
        print(f"  one udpin link + router  {s:6.2f} s  intact {ok}")


async def _sink(received: bytearray, ready: asyncio.Event, hello: bytes):
    async def client(reader, writer):
        writer.write(hello)
        ready.set()
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):   # the run ends first
            while data := await reader.read(65536):
                received.extend(data)
    server = await asyncio.start_server(client, "127.0.0.1", 0)
    return server, server.sockets[0].getsockname()[1]


async def part2(n_frames: int) -> None:
    enc = [mav.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 2)]
    hellos = [bytes(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(e)) for e in enc]
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    burst = b"".join(bytes(mav.MAVLink_command_long_message(2, 1, 400, 0, i, 0, 0, 0, 0, 0, 0).pack(gcs))
                     for i in range(n_frames))
    got = [bytearray(), bytearray()]
    ready = [asyncio.Event(), asyncio.Event()]
    servers = [await _sink(got[i], ready[i], hellos[i]) for i in range(2)]
    router = Router([parse_endpoint("tcp:127.0.0.1:0", "listen")]
                    + [parse_endpoint(f"tcp:127.0.0.1:{p}", "to") for _, p in servers])
    await router.start()
    for e in ready:
        await e.wait()
    await asyncio.sleep(0.2)
    _, writer = await asyncio.open_connection("127.0.0.1", int(router.listening[0].rsplit(":", 1)[1]))
    t0 = time.perf_counter()
    writer.write(burst)
    want = len(hellos[0]) + len(burst)
    while len(got[1]) < want:
        await asyncio.sleep(0.001)
    s = time.perf_counter() - t0
    leaked = sum(f.msgid == 76 for f in FrameSplitter().feed(bytes(got[0])))
    print(f"router: {n_frames} targeted COMMAND_LONG frames in {s:.2f} s = {n_frames / s:,.0f} frames/s "
          f"({len(burst) / s / 1e6:.2f} MB/s); reached the other vehicle: {leaked}")
    writer.close()
    await router.aclose()
    for server, _ in servers:
        server.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--items", type=int, default=200, help="mission items per vehicle (200)")
    p.add_argument("--frames", type=int, default=10000, help="frames through the router (10000)")
    p.add_argument("--skip-sitl", action="store_true", help="only part 2")
    args = p.parse_args()
    if not args.skip_sitl:
        part1(args.items)
    asyncio.run(part2(args.frames))


if __name__ == "__main__":
    main()
