"""The same client in asyncio: every node on the bus, then one second of each axis's signals.

    python docs/examples/status_async.py
"""

import argparse
import asyncio
import collections

from smofc.client import AsyncClient

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--channel", default="imdu")
ap.add_argument("--interface", default="localbus")
a = ap.parse_args()


async def main() -> None:
    async with AsyncClient(interface=a.interface, channel=a.channel) as c:
        for n in await c.discover():
            print(f"node {n.node} {n.role}: {n.state} (protocol {n.protocol})")
        per_axis: collections.Counter[int] = collections.Counter()
        stream = c.signals()
        loop = asyncio.get_running_loop()
        end = loop.time() + 1.0
        async for s in stream:
            per_axis[s.node] += 1
            if loop.time() > end:
                break
        for node, count in sorted(per_axis.items()):
            print(f"axis {node}: {count} samples in 1 s")
        print(f"losses {stream.losses()}")


asyncio.run(main())
