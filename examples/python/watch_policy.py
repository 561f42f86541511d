#!/usr/bin/env python3
"""Prints each new policy's version and known fraction, and draws its type map as text.

It asks the learner's `policy/latest?format=json` queryable for the current policy (JSON),
then follows every publication on `policy` (postcard, decoded by snake_wire). A policy not
newer than the last one printed is skipped. The map has one character per cell: the
letter of the cell's type (A = type 0, B = type 1 ...) where a state of the cell has
known-ness above 0, else `.`; with several headings per cell (the snake MDP: --headings 4)
a cell shows the majority type of its known headings, the smaller type on a tie, as
`snakectl render` does. Row y = 0 is printed last, so the start corner (0, 0) is at the
bottom left.

    python watch_policy.py --connect tcp/127.0.0.1:7447 --fleet default --count 5
    python watch_policy.py --connect tcp/127.0.0.1:7447 --once     # the current one, and exit
    python watch_policy.py --decode-file policy.bin     # one postcard Policy, as JSON
"""

import json
import math
import queue
import sys

import numpy as np

import snake_keys
import snake_wire

LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"


def known_fraction(policy):
    """The mean known-ness over states (keyexprs Policy::known_fraction)."""
    k = np.asarray(policy["knownness"], dtype=np.float32).astype(np.float64)
    return float(k.mean()) if len(k) else 0.0


def type_map(policy, headings, width):
    """The text map of `policy`'s learned types: a list of rows, top row first."""
    n = len(policy["types"])
    if len(policy["knownness"]) != n or n % headings:
        raise ValueError(f"{n} states do not make cells of {headings} headings")
    cells = n // headings
    if width is None:
        width = math.isqrt(cells)
        if width * width != cells:
            raise ValueError(f"{cells} cells are not a square: give --width")
    if cells % width:
        raise ValueError(f"{cells} cells do not make rows of {width}")
    letters = []
    for c in range(cells):
        votes = {}
        for s in range(c * headings, (c + 1) * headings):
            if policy["knownness"][s] > 0:
                t = policy["types"][s]
                votes[t] = votes.get(t, 0) + 1
        if votes:
            t = min(votes, key=lambda t: (-votes[t], t))
            letters.append(LETTERS[t] if t < len(LETTERS) else "?")
        else:
            letters.append(".")
    rows = ["".join(letters[y * width : (y + 1) * width]) for y in range(cells // width)]
    return rows[::-1]


def describe(policy, via):
    return (f"policy v{policy['version']} known {known_fraction(policy):.6f} types {policy['n_types']} "
            f"agent {policy['agent']} sim {policy['sim_transitions']} real {policy['real_transitions']} ({via})")


def decode_file(path):
    """Decodes one postcard Policy from `path` and prints it as JSON; exit 1 if it is not one."""
    print(json.dumps(snake_keys.decode_file(path, snake_wire.decode_policy, "Policy")))


def print_once(session, keys, args):
    """Prints the newest policy answering the JSON query (3 s), or fails saying none did."""
    best, errors = None, []
    for reply in session.get(keys.policy_latest_json(), timeout=3.0):
        if reply.ok is None:
            errors.append(reply.err.payload.to_string())
            continue
        try:
            policy = json.loads(reply.ok.payload.to_bytes())
            if best is None or policy["version"] > best["version"]:
                best = policy
        except (ValueError, KeyError, TypeError) as e:
            errors.append(f"unreadable reply: {e}")
    session.close()
    if best is None:
        why = f": {'; '.join(errors)}" if errors else " within 3 s"
        snake_keys.fail(f"no policy from {keys.policy_latest_json()}{why}")
    try:
        lines = [describe(best, "json")] + ([] if args.no_map else type_map(best, args.headings, args.width))
    except (ValueError, KeyError, TypeError) as e:
        snake_keys.fail(f"unusable policy: {e}")
    print("\n".join(lines), flush=True)


def main():
    p = snake_keys.parser(__doc__.splitlines()[0])
    p.add_argument("--count", type=int, metavar="N", help="stop after N policies")
    p.add_argument("--headings", type=int, default=1,
                   help="states per cell: 1 on the grid (default), 4 on the snake MDP")
    p.add_argument("--width", type=int, help="cells per row (default: the square root of the cell count)")
    p.add_argument("--no-map", action="store_true", help="print the version lines only")
    p.add_argument("--once", action="store_true", help="print the current policy (JSON query) and exit")
    p.add_argument("--decode-file", metavar="PATH", help="decode one postcard Policy from PATH, print JSON, exit")
    args = p.parse_args()
    if args.decode_file:
        decode_file(args.decode_file)
        return
    if args.headings < 1 or (args.width is not None and args.width < 1):
        p.error("--headings and --width must be at least 1")
    keys = snake_keys.fleet_keys(p, args)
    stop = snake_keys.Stop()
    session = snake_keys.open_session(p, args)
    if args.once:
        print_once(session, keys, args)
        return
    inbox = queue.Queue()
    sub = session.declare_subscriber(keys.policy(), lambda s: inbox.put(("postcard", s.payload.to_bytes())))

    def on_reply(reply):
        if reply.ok is not None:
            inbox.put(("json", reply.ok.payload.to_bytes()))

    session.get(keys.policy_latest_json(), on_reply, timeout=2.0)
    print(f"ready: subscribed to {keys.policy()}", flush=True)

    printed, newest, malformed = 0, -1, 0
    def enough():
        return args.count is not None and printed >= args.count

    for via, payload in snake_keys.arrivals(inbox, stop, args.duration, enough):
        try:
            if via == "json":
                policy = json.loads(payload)
                if not isinstance(policy, dict) or not isinstance(policy.get("version"), int):
                    raise ValueError("not a policy object")
            else:
                policy = snake_wire.decode_policy(payload)
            if policy["version"] <= newest:
                continue
            lines = [describe(policy, via)]
            if not args.no_map:
                lines += type_map(policy, args.headings, args.width)
        except (ValueError, KeyError, TypeError) as e:  # Malformed and WrongSchema are ValueErrors
            malformed += 1
            print(f"skipped a policy ({via}): {e}", file=sys.stderr)
            continue
        newest = policy["version"]
        printed += 1
        print("\n".join(lines) + "\n", flush=True)
    sub.undeclare()
    session.close()
    if malformed:
        print(f"skipped {malformed} undecodable or unusable policies", file=sys.stderr)


if __name__ == "__main__":
    main()
