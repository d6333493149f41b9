#!/usr/bin/python3
"""A rosbridge v2 websocket server as a rospy node, written from the published rosbridge v2
protocol spec (rosbridge_suite's server is in no registry).

Ops: advertise, unadvertise, publish, subscribe (throttle_rate, queue_length; compression is
ignored: everything goes out as JSON text), unsubscribe, call_service (`/rosapi/topic_type`
from the master's topic types; any other service answers result false). Messages map to
JSON as rosbridge maps them: uint8[]/char[] as base64 text, time and duration as
{secs, nsecs}, nested messages as objects, arrays as lists.

Prints `rosbridge ready PORT` on stdout once listening (`--port 0` picks a free port).
Exits cleanly on SIGTERM or SIGINT.
"""

import argparse
import asyncio
import base64
import collections
import json
import math
import signal
import sys
import time

import genpy
import rosgraph
import roslib.message
import rospy

PRIMITIVE_INT = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
                 "byte", "char"}
PRIMITIVE_FLOAT = {"float32", "float64"}


def norm_type(t):
    """`pkg/msg/Type` or `pkg/Type` -> `pkg/Type`."""
    parts = [p for p in (t or "").split("/") if p]
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    return "/".join(parts)


def message_class(t):
    t = norm_type(t)
    if t == "Header":
        t = "std_msgs/Header"
    cls = roslib.message.get_message_class(t) if t else None
    if cls is None:
        raise ValueError("cannot load message type %r" % t)
    return cls


def split_array(t):
    """('float64', True) for 'float64[]' or 'float64[9]'; (t, False) otherwise."""
    if t.endswith("]"):
        return t[: t.index("[")], True
    return t, False


# --- message -> JSON ---------------------------------------------------------------------

def to_json(val, t):
    base, is_array = split_array(t)
    if is_array:
        if base in ("uint8", "char"):
            raw = val if isinstance(val, (bytes, bytearray)) else bytes(bytearray(val))
            return base64.b64encode(raw).decode("ascii")
        return [to_json(v, base) for v in val]
    if base in ("time", "duration"):
        return {"secs": int(val.secs), "nsecs": int(val.nsecs)}
    if base in PRIMITIVE_FLOAT:
        f = float(val)
        return f if math.isfinite(f) else None
    if base in PRIMITIVE_INT:
        return int(val)
    if base == "bool":
        return bool(val)
    if base == "string":
        return val if isinstance(val, str) else val.decode("utf-8", "replace")
    if isinstance(val, genpy.Message):
        return msg_to_json(val)
    return val


def msg_to_json(msg):
    return {slot: to_json(getattr(msg, slot), t)
            for slot, t in zip(msg.__slots__, msg._slot_types)}


# --- JSON -> message ---------------------------------------------------------------------

def from_json(val, t):
    base, is_array = split_array(t)
    if is_array:
        if base in ("uint8", "char"):
            if isinstance(val, str):
                return base64.b64decode(val)
            return bytes(bytearray(int(v) for v in (val or [])))
        return [from_json(v, base) for v in (val or [])]
    if base in ("time", "duration"):
        cls = genpy.Time if base == "time" else genpy.Duration
        val = val or {}
        secs = val.get("secs", val.get("sec", 0))
        nsecs = val.get("nsecs", val.get("nanosec", 0))
        return cls(int(secs), int(nsecs))
    if base in PRIMITIVE_FLOAT:
        return float(val) if val is not None else float("nan")
    if base in PRIMITIVE_INT:
        return int(val)
    if base == "bool":
        return bool(val)
    if base == "string":
        return str(val)
    return json_to_msg(val or {}, message_class(base))


def json_to_msg(d, cls):
    msg = cls()
    if not isinstance(d, dict):
        raise ValueError("expected an object for %s, got %r" % (cls._type, d))
    for slot, t in zip(msg.__slots__, msg._slot_types):
        if slot in d:
            setattr(msg, slot, from_json(d[slot], t))
    return msg


# --- the server --------------------------------------------------------------------------

def master_topic_types():
    """{topic: type} as the master knows them (blocking XML-RPC)."""
    return dict(rosgraph.Master("/rosbridge").getTopicTypes())


class Subscription:
    """One client's subscription: throttled, at most `queue_length` waiting."""

    def __init__(self, conn, topic, throttle_ms, queue_length):
        self.conn = conn
        self.topic = topic
        self.throttle = max(0.0, throttle_ms / 1000.0)
        self.queue = collections.deque(maxlen=max(1, queue_length) if queue_length else None)
        self.last_sent = 0.0
        self.timer = None
        self.sub = None

    def offer(self, text):
        """On the loop: a message came (already JSON text)."""
        if self.sub is None:
            return
        if self.throttle <= 0.0:
            self.conn.out(text)
            return
        self.queue.append(text)
        self.flush()

    def flush(self):
        self.timer = None
        if not self.queue or self.sub is None:
            return
        now = time.monotonic()
        wait = self.last_sent + self.throttle - now
        if wait > 0:
            if self.timer is None:
                self.timer = self.conn.loop.call_later(wait, self.flush)
            return
        self.last_sent = now
        self.conn.out(self.queue.popleft())
        if self.queue:
            self.timer = self.conn.loop.call_later(self.throttle, self.flush)

    def close(self):
        if self.sub is not None:
            self.sub.unregister()
            self.sub = None
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None


class Connection:
    def __init__(self, ws, loop):
        self.ws = ws
        self.loop = loop
        self.outbox = asyncio.Queue()
        self.publishers = {}  # topic -> (rospy.Publisher, class)
        self.subscriptions = {}  # topic -> Subscription

    def out(self, text):
        self.outbox.put_nowait(text)

    def send(self, obj):
        self.out(json.dumps(obj, allow_nan=False))

    def status(self, level, msg, id_=None):
        m = {"op": "status", "level": level, "msg": msg}
        if id_ is not None:
            m["id"] = id_
        self.send(m)

    async def writer(self):
        while True:
            text = await self.outbox.get()
            await self.ws.send(text)

    async def handle(self, m):
        op = m.get("op")
        id_ = m.get("id")
        topic = m.get("topic")
        if op == "advertise":
            self.advertise(topic, m.get("type"), bool(m.get("latch", False)), id_)
        elif op == "unadvertise":
            p = self.publishers.pop(topic, None)
            if p is not None:
                p[0].unregister()
        elif op == "publish":
            if topic not in self.publishers:
                types = await self.loop.run_in_executor(None, master_topic_types)
                if topic not in types:
                    self.status("error", "publish to %s: not advertised and its type is "
                                "unknown" % topic, id_)
                    return
                self.advertise(topic, types[topic], False, id_)
            pub, cls = self.publishers.get(topic, (None, None))
            if pub is None:
                return
            try:
                pub.publish(json_to_msg(m.get("msg") or {}, cls))
            except Exception as e:  # a malformed message is the client's error
                self.status("error", "publish to %s: %s" % (topic, e), id_)
        elif op == "subscribe":
            await self.subscribe(m, topic, id_)
        elif op == "unsubscribe":
            s = self.subscriptions.pop(topic, None)
            if s is not None:
                s.close()
        elif op == "call_service":
            await self.call_service(m, id_)
        else:
            self.status("warning", "unsupported op %r" % op, id_)

    def advertise(self, topic, type_, latch, id_):
        try:
            cls = message_class(type_)
        except Exception as e:
            self.status("error", "advertise %s: %s" % (topic, e), id_)
            return
        if topic in self.publishers:
            if self.publishers[topic][1] is cls:
                return
            self.publishers.pop(topic)[0].unregister()
        self.publishers[topic] = (rospy.Publisher(topic, cls, queue_size=10, latch=latch), cls)

    async def subscribe(self, m, topic, id_):
        type_ = m.get("type")
        if not type_:
            types = await self.loop.run_in_executor(None, master_topic_types)
            type_ = types.get(topic)
            if not type_:
                self.status("error", "subscribe %s: its type is unknown" % topic, id_)
                return
        try:
            cls = message_class(type_)
        except Exception as e:
            self.status("error", "subscribe %s: %s" % (topic, e), id_)
            return
        old = self.subscriptions.pop(topic, None)
        if old is not None:
            old.close()
        s = Subscription(self, topic, float(m.get("throttle_rate") or 0),
                         int(m.get("queue_length") or 0))
        loop = self.loop

        def callback(msg, s=s, topic=topic):
            # On a rospy thread: encode here, hand the text to the loop.
            try:
                text = json.dumps({"op": "publish", "topic": topic, "msg": msg_to_json(msg)},
                                  allow_nan=False)
            except Exception as e:
                sys.stderr.write("rosbridge: cannot encode %s: %s\n" % (topic, e))
                return
            try:
                loop.call_soon_threadsafe(s.offer, text)
            except RuntimeError:  # the loop is closed: shutting down
                pass

        s.sub = True  # placeholder until the subscriber exists (offer checks it)
        s.sub = rospy.Subscriber(topic, cls, callback, queue_size=max(1, s.queue.maxlen or 10))
        self.subscriptions[topic] = s

    async def call_service(self, m, id_):
        service = m.get("service")
        reply = {"op": "service_response", "service": service}
        if id_ is not None:
            reply["id"] = id_
        if service == "/rosapi/topic_type":
            asked = (m.get("args") or {}).get("topic", "")
            try:
                types = await self.loop.run_in_executor(None, master_topic_types)
            except Exception as e:
                reply.update(values="the master did not answer: %s" % e, result=False)
            else:
                # As rosapi: an unknown topic has the empty type.
                reply.update(values={"type": types.get(asked, "")}, result=True)
        else:
            reply.update(values="Service %s does not exist" % service, result=False)
        self.send(reply)

    def close(self):
        for s in self.subscriptions.values():
            s.close()
        self.subscriptions.clear()
        for pub, _ in self.publishers.values():
            pub.unregister()
        self.publishers.clear()


async def serve(port):
    import websockets

    loop = asyncio.get_running_loop()
    stop = loop.create_future()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, lambda: stop.done() or stop.set_result(None))

    async def handler(ws, path=None):
        conn = Connection(ws, loop)
        writer = asyncio.ensure_future(conn.writer())
        try:
            async for raw in ws:
                if isinstance(raw, bytes):
                    raw = raw.decode("utf-8", "replace")
                try:
                    m = json.loads(raw)
                except ValueError:
                    conn.status("error", "not JSON")
                    continue
                try:
                    await conn.handle(m)
                except Exception as e:
                    conn.status("error", "%s: %s" % (m.get("op"), e), m.get("id"))
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            writer.cancel()
            conn.close()

    server = await websockets.serve(handler, "127.0.0.1", port, max_size=None,
                                    max_queue=None)
    actual = server.sockets[0].getsockname()[1]
    print("rosbridge ready %d" % actual, flush=True)
    await stop
    server.close()
    await server.wait_closed()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=9090)
    args = ap.parse_args(rospy.myargv()[1:])
    rospy.init_node("rosbridge_websocket", anonymous=True, disable_signals=True)
    try:
        asyncio.run(serve(args.port))
    finally:
        rospy.signal_shutdown("rosbridge stopped")


if __name__ == "__main__":
    main()
