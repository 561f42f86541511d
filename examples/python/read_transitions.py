#!/usr/bin/env python3
"""Subscribes to a fleet's transition batches and decodes them into a numpy structured array.

Each batch (postcard `TransitionBatch`, keyexprs/README.md) is decoded by snake_wire; its
packed records become rows of `snake_wire.RECORD_DTYPE` (state, action, outcome, reward,
flags, forward, lateral, turn). A batch sent again (same worker, run and sequence number) is
counted once. A malformed payload is counted and skipped. At the end it prints a summary
(with --json, one JSON line) and, with --save, writes the array to a .npy file.

    python read_transitions.py --connect tcp/127.0.0.1:7447 --fleet default --duration 10
    python read_transitions.py --decode-file batch.bin      # one payload from a file, as JSON
"""

import json
import queue
import sys
import time

import numpy as np

import snake_keys
import snake_wire


def summarize(records):
    """Sums, maxima and flag counts of the records (for a quick look, and the tests)."""
    if len(records) == 0:
        return {"sums": {}, "max": {}, "flags": {}}
    flags = records["flags"]
    return {
        "sums": {
            "state": int(records["state"].astype(np.uint64).sum()),
            "action": int(records["action"].astype(np.uint64).sum()),
            "outcome": int(records["outcome"].astype(np.uint64).sum()),
            "reward": float(records["reward"].astype(np.float64).sum()),
            "forward": float(records["forward"].astype(np.float64).sum()),
            "lateral": float(records["lateral"].astype(np.float64).sum()),
            "turn": float(records["turn"].astype(np.float64).sum()),
        },
        "max": {k: int(records[k].max()) for k in ("state", "action", "outcome")},
        "flags": {
            "has_displacement": int(np.count_nonzero(flags & snake_wire.HAS_DISPLACEMENT)),
            "wall_contact": int(np.count_nonzero(flags & snake_wire.WALL_CONTACT)),
            "off_cell": int(np.count_nonzero(flags & snake_wire.OFF_CELL)),
        },
    }


def record_json(row):
    """One record as a JSON-ready dict (floats exactly as the f32 on the wire)."""
    return {name: row[name].item() for name in snake_wire.RECORD_DTYPE.names}


def decode_file(path):
    """Decodes one payload from `path` and prints it as JSON; exit 1 if it is not a batch."""
    batch = snake_keys.decode_file(path, snake_wire.decode_batch, "TransitionBatch")
    records = batch.pop("records")
    batch["bad_flags"] = snake_wire.check_records(records)
    batch["transitions"] = [record_json(r) for r in records]
    print(json.dumps(batch))


def main():
    p = snake_keys.parser(__doc__.splitlines()[0])
    p.add_argument("--count", type=int, metavar="N", help="stop once N transitions were decoded")
    p.add_argument(
        "--idle",
        type=float,
        metavar="S",
        help="stop once no batch came for S seconds after the first one",
    )
    p.add_argument("--json", action="store_true", help="one JSON line per batch and for the summary")
    p.add_argument("--save", metavar="FILE.npy", help="write the decoded records to FILE.npy")
    p.add_argument("--decode-file", metavar="PATH", help="decode one batch payload from PATH, print JSON, exit")
    args = p.parse_args()
    if args.decode_file:
        decode_file(args.decode_file)
        return
    keys = snake_keys.fleet_keys(p, args)
    stop = snake_keys.Stop()
    session = snake_keys.open_session(p, args)
    inbox = queue.Queue()
    sub = session.declare_subscriber(
        keys.all_transitions(),
        lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes())),
    )
    print(f"ready: subscribed to {keys.all_transitions()}", flush=True)

    seen = set()  # (source, worker, run, seq)
    parts, per_worker = [], {}
    counts = dict(batches=0, transitions=0, duplicates=0, malformed=0, wrong_schema=0,
                  wrong_fleet=0, key_mismatch=0, bad_flags=0)
    last = None

    def enough():
        idle = args.idle is not None and last is not None and time.monotonic() - last >= args.idle
        return idle or (args.count is not None and counts["transitions"] >= args.count)

    for key, payload in snake_keys.arrivals(inbox, stop, args.duration, enough):
        last = time.monotonic()
        try:
            batch = snake_wire.decode_batch(payload)
        except snake_wire.WrongSchema as e:
            counts["wrong_schema"] += 1
            print(f"skipped a batch on {key}: {e}", file=sys.stderr)
            continue
        except snake_wire.Malformed as e:
            counts["malformed"] += 1
            print(f"skipped a malformed payload on {key}: {e}", file=sys.stderr)
            continue
        if batch["fleet"] != keys.fleet:
            counts["wrong_fleet"] += 1
            continue
        if snake_keys.FleetKeys.transitions_sender(key) != (batch["source"], batch["worker_id"]):
            counts["key_mismatch"] += 1
            continue
        records = batch["records"]
        why = snake_wire.check_records(records)
        if why:
            counts["bad_flags"] += 1
            print(f"skipped a batch on {key}: {why}", file=sys.stderr)
            continue
        ident = (batch["source"], batch["worker_id"], batch["run_id"], batch["seq"])
        if ident in seen:
            counts["duplicates"] += 1
            continue
        seen.add(ident)
        counts["batches"] += 1
        counts["transitions"] += len(records)
        name = f"{batch['source']}/{batch['worker_id']}"
        per_worker[name] = per_worker.get(name, 0) + len(records)
        parts.append(records)
        line = {k: batch[k] for k in ("source", "worker_id", "run_id", "seq", "policy_version")}
        line["transitions"] = len(records)
        if args.json:
            print(json.dumps(line), flush=True)
        else:
            print(f"{name} run {batch['run_id']:#x} seq {batch['seq']}: {len(records)} transitions "
                  f"(policy v{batch['policy_version']})", flush=True)
    sub.undeclare()
    session.close()

    records = np.concatenate(parts) if parts else np.zeros(0, snake_wire.RECORD_DTYPE)
    if args.save:
        np.save(args.save, records)
    summary = {"event": "summary", **counts, "per_worker": per_worker, **summarize(records)}
    skipped = sum(counts[k] for k in ("malformed", "wrong_schema", "wrong_fleet", "key_mismatch", "bad_flags"))
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(f"{counts['batches']} batches, {counts['transitions']} transitions "
              f"({counts['duplicates']} resent batches counted once) in an array of dtype {records.dtype}")
    if skipped:
        print(f"skipped {skipped} payloads: " + ", ".join(
            f"{counts[k]} {k}" for k in ("malformed", "wrong_schema", "wrong_fleet", "key_mismatch", "bad_flags")
            if counts[k]), file=sys.stderr)


if __name__ == "__main__":
    main()
