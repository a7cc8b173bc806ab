#!/usr/bin/env python3
"""Self time per op from a `bench_diffusion --profile` Chrome trace.

usage: profile_summary.py trace.json [top]

libtorch's legacy profiler nests events (aten::conv2d > aten::convolution > ... > the kernel);
an op's self time is its duration minus that of the events directly inside it, per thread.
"""
import collections
import json
import sys


def main():
    events = json.load(open(sys.argv[1]))
    if isinstance(events, dict):
        events = events.get("traceEvents", [])
    top = int(sys.argv[2]) if len(sys.argv) > 2 else 25
    by_thread = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and "dur" in e:
            by_thread[e.get("tid")].append(e)
    self_us = collections.Counter()
    calls = collections.Counter()
    for evs in by_thread.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack = []  # [end, event, child time]
        for e in evs:
            while stack and e["ts"] >= stack[-1][0]:
                end, done, child = stack.pop()
                self_us[done["name"]] += done["dur"] - child
            if stack:
                stack[-1][2] += e["dur"]
            stack.append([e["ts"] + e["dur"], e, 0.0])
            calls[e["name"]] += 1
        while stack:
            end, done, child = stack.pop()
            self_us[done["name"]] += done["dur"] - child
    total = sum(self_us.values())
    print(f"{'op':<40} {'calls':>7} {'self s':>8} {'%':>6}")
    for name, us in self_us.most_common(top):
        print(f"{name:<40} {calls[name]:>7} {us / 1e6:>8.2f} {100 * us / total:>6.1f}")
    print(f"{'total':<40} {'':>7} {total / 1e6:>8.2f}")


if __name__ == "__main__":
    main()
