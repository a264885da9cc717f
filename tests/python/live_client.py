"""A Foxglove WebSocket client the project did not write (Python's `websockets` package):
connects to ws://127.0.0.1:PORT with the protocol's subprotocol, takes the server's
`serverInfo` and `advertise`, subscribes to `/state` and waits for one binary message frame.
Says "subscribed" on stderr once subscribed; writes what it saw to OUT as JSON."""
import asyncio
import json
import struct
import sys

from websockets.asyncio.client import connect

# The Foxglove SDK's name of the protocol's first version (`foxglove.websocket.v1` before it).
SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = {"/state", "/command", "/stage", "/events", "/tf", "/scene"}


async def main(port, out):
    seen = {"channels": {}}
    async with connect(
        f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None
    ) as ws:
        seen["subprotocol"] = ws.subprotocol
        ids = {}
        while "server_info" not in seen or not TOPICS <= set(ids):
            message = json.loads(await ws.recv())
            if message["op"] == "serverInfo":
                seen["server_info"] = message
            elif message["op"] == "advertise":
                for ch in message["channels"]:
                    ids[ch["topic"]] = ch["id"]
                    seen["channels"][ch["topic"]] = {
                        "schema_name": ch["schemaName"],
                        "encoding": ch["encoding"],
                        "schema_encoding": ch.get("schemaEncoding"),
                    }
        subscription = 7
        await ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": subscription, "channelId": ids["/state"]}],
                }
            )
        )
        print("subscribed", file=sys.stderr, flush=True)
        while True:
            frame = await ws.recv()
            if isinstance(frame, bytes) and frame[0] == 0x01:
                opcode, sub, log_time = struct.unpack_from("<BIQ", frame)
                seen["frame"] = {
                    "opcode": opcode,
                    "subscription": sub,
                    "log_time": log_time,
                    "payload": json.loads(frame[13:]),
                }
                if sub == subscription:
                    break
    with open(out, "w") as f:
        json.dump(seen, f)


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1]), sys.argv[2]))
