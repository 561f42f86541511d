"""The snake-rl key expressions and how a script reaches a fleet.

The keys mirror keyexprs/src/keys.rs (`FleetKeys`), the one place the Rust side builds them;
change both together. Every key of fleet F starts with `snake/F/v1`.
"""

import argparse
import json
import queue
import re
import signal
import sys
import time

ROOT = "snake"  # keys.rs: ROOT
KEY_VERSION = "v1"  # keys.rs: KEY_VERSION
FORMAT_PARAM = "format"  # keys.rs: FORMAT_PARAM
FORMAT_JSON = "json"  # keys.rs: FORMAT_JSON

_SEGMENT = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # keys.rs: check_segment


def is_segment(name):
    """Whether `name` can stand as one key segment (keys.rs `check_segment`)."""
    return bool(_SEGMENT.match(name))


class FleetKeys:
    """The key expressions of one fleet (keys.rs `FleetKeys`)."""

    def __init__(self, fleet):
        if not _SEGMENT.match(fleet):
            raise ValueError(
                f"fleet {fleet!r} is not a valid key segment: use 1-64 characters from [A-Za-z0-9_.-]"
            )
        self.fleet = fleet
        self.base = f"{ROOT}/{fleet}/{KEY_VERSION}"

    def all_transitions(self):
        """`snake/<fleet>/v1/transitions/**`: every worker's batches."""
        return f"{self.base}/transitions/**"

    def policy(self):
        """`snake/<fleet>/v1/policy`: each new policy, postcard."""
        return f"{self.base}/policy"

    def policy_latest_json(self):
        """`snake/<fleet>/v1/policy/latest?format=json`: the learner's queryable, JSON."""
        return f"{self.base}/policy/latest?{FORMAT_PARAM}={FORMAT_JSON}"

    def learner_stats(self, learner_id="*"):
        """`snake/<fleet>/v1/stats/learner/<id>`: the learner's stats, JSON."""
        return f"{self.base}/stats/learner/{learner_id}"

    @staticmethod
    def transitions_sender(key):
        """`(source, worker id)` of `snake/<fleet>/v1/transitions/<sim|real>/<worker>`, else None."""
        parts = key.split("/")
        if (
            len(parts) == 6
            and parts[0] == ROOT
            and parts[2] == KEY_VERSION
            and parts[3] == "transitions"
            and parts[4] in ("sim", "real")
            and _SEGMENT.match(parts[1])
            and _SEGMENT.match(parts[5])
        ):
            return parts[4], parts[5]
        return None


def parser(description):
    """An argument parser with the options every script shares."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="Zenoh endpoint of a router or peer, e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument("--fleet", default="default", help="fleet name (default: default)")
    p.add_argument(
        "--mode",
        choices=["client", "peer"],
        default="client",
        help="Zenoh mode (default: client)",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S seconds (default: run until Ctrl-C)",
    )
    return p


def fleet_keys(p, args):
    """The fleet's keys, or a usage error (exit 2) naming the bad fleet."""
    try:
        return FleetKeys(args.fleet)
    except ValueError as e:
        p.error(str(e))


def open_session(p, args):
    """A session to `--connect` only: multicast scouting off, no listener, `--mode`."""
    import zenoh

    if not args.connect:
        p.error("--connect ENDPOINT is required (e.g. tcp/127.0.0.1:7447)")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    try:
        return zenoh.open(conf)
    except Exception as e:  # zenoh.ZError and config errors
        fail(f"cannot open a Zenoh session to {args.connect} ({args.mode}): {e}")


def fail(message):
    """Prints `message` to stderr and exits with status 1 (no traceback)."""
    print(f"{sys.argv[0]}: error: {message}", file=sys.stderr)
    sys.exit(1)


def decode_file(path, decode, what):
    """`decode` of the bytes in `path`; exit 1, saying why, if they are not a `what`."""
    import snake_wire

    try:
        with open(path, "rb") as f:
            payload = f.read()
    except OSError as e:
        fail(f"cannot read {path}: {e}")
    try:
        return decode(payload)
    except (snake_wire.Malformed, snake_wire.WrongSchema) as e:
        fail(f"{path} is not a schema-{snake_wire.SCHEMA_VERSION} {what}: {e}")


def arrivals(inbox, stop, duration, enough):
    """Yields what the subscribers queued in `inbox`, until a stop signal, `duration` seconds
    (None: no limit) or `enough()`."""
    start = time.monotonic()
    while not stop.requested and not enough():
        if duration is not None and time.monotonic() - start >= duration:
            return
        try:
            yield inbox.get(timeout=0.1)
        except queue.Empty:
            continue


class Stop:
    """Set by SIGINT/SIGTERM, so the scripts finish and print their summary."""

    def __init__(self):
        self.requested = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, *_):
        self.requested = True
