#!/usr/bin/env python3
"""Writes the learner's stats (JSON on `stats/learner/<id>`) as TensorBoard scalars.

Every numeric field of a stats message (keyexprs/src/stats.rs `LearnerStats`) becomes the
scalar `learner/<field>`, and every rejection counter `learner/rejected/<kind>`; fields
that are null (no checkpoint yet ...) are left out. The step is the learner's uptime in
milliseconds (`uptime_s` x 1000, truncated), so that a learner's points keep their order;
each learner id writes to its own run, `LOGDIR/<id>`. Uses `tensorboard.summary.Writer`
(tensorboard's own writer, no TensorFlow or torch needed). A message that is not a stats
object is counted and skipped.

    python to_tensorboard.py --connect tcp/127.0.0.1:7447 --fleet default --logdir runs/snake
    tensorboard --logdir runs/snake
"""

import json
import os
import queue
import sys

import snake_keys


def scalars(stats):
    """The `(tag, value)` pairs of one stats message."""
    out = []
    for name, v in stats.items():
        if isinstance(v, (int, float)):  # a bool (planner_alive) is 0 or 1
            out.append((f"learner/{name}", float(v)))
        elif name == "rejected" and isinstance(v, dict):
            out += [(f"learner/rejected/{k}", float(n)) for k, n in v.items()
                    if isinstance(n, (int, float)) and not isinstance(n, bool)]
    return out


def main():
    p = snake_keys.parser(__doc__.splitlines()[0])
    p.add_argument("--logdir", default="runs/snake", help="TensorBoard log directory (default: runs/snake)")
    p.add_argument("--learner", default="*", metavar="ID", help="learner id (default: every learner)")
    p.add_argument("--count", type=int, metavar="N", help="stop after N stats messages")
    args = p.parse_args()
    try:
        from tensorboard.summary import Writer
    except ImportError:
        snake_keys.fail("the tensorboard package is not installed: pip install tensorboard")
    keys = snake_keys.fleet_keys(p, args)
    if args.learner != "*" and not snake_keys.is_segment(args.learner):
        p.error(f"learner id {args.learner!r} is not a valid key segment")
    stop = snake_keys.Stop()
    session = snake_keys.open_session(p, args)
    inbox = queue.Queue()
    key = keys.learner_stats(args.learner)
    sub = session.declare_subscriber(key, lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes())))
    print(f"ready: subscribed to {key}, writing to {args.logdir}", flush=True)

    writers, written, malformed = {}, 0, 0
    def enough():
        return args.count is not None and written >= args.count

    try:
        for key_expr, payload in snake_keys.arrivals(inbox, stop, args.duration, enough):
            learner_id = key_expr.rsplit("/", 1)[-1]
            try:
                stats = json.loads(payload)
                uptime = stats["uptime_s"]
                if not isinstance(uptime, (int, float)) or not 0 <= uptime < 1e12:
                    raise ValueError(f"uptime_s {uptime!r}")
            except (ValueError, KeyError, TypeError) as e:
                malformed += 1
                print(f"skipped a stats message on {key_expr}: {e}", file=sys.stderr)
                continue
            if learner_id not in writers:
                writers[learner_id] = Writer(os.path.join(args.logdir, learner_id))
            w = writers[learner_id]
            step = int(uptime * 1000)
            for tag, value in scalars(stats):
                w.add_scalar(tag, value, step)
            w.flush()
            written += 1
            print(f"{learner_id}: step {step} policy v{stats.get('policy_version')} "
                  f"sim {stats.get('sim_transitions')} known {stats.get('known_fraction')}", flush=True)
    except OSError as e:
        snake_keys.fail(f"cannot write to {args.logdir}: {e}")
    finally:
        sub.undeclare()
        session.close()
        for w in writers.values():
            w.close()
    print(f"wrote {written} stats messages to {args.logdir}", flush=True)
    if malformed:
        print(f"skipped {malformed} malformed stats messages", file=sys.stderr)


if __name__ == "__main__":
    main()
