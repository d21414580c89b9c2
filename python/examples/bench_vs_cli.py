"""Times phasedp.solve against the CLI's solve phases on the same machine, alternating runs:
    python python/examples/bench_vs_cli.py   (after cargo build --release and pip install ./python)
"""
import json, subprocess, sys, time, os
import phasedp
BIN = os.environ.get("PHASEDP_BIN", os.path.join(os.path.dirname(__file__), "..", "..", "target", "release", "phasedp"))
for n in [1024, 4096]:
    sc = phasedp.Scenario().with_values({"grid.size": [n, n]})
    for rep in range(3):
        # CLI: its own phases (cone + solve + rollout) from summary.json
        subprocess.run([BIN, "solve", "--grid", f"{n}x{n}", "--backend", "cpu", "--quiet", "--out", "/tmp/bench_cli"], check=True)
        t = json.load(open("/tmp/bench_cli/summary.json"))["timings_s"]
        cli = t["cone"] + t["solve"] + t["rollout"]
        a = time.perf_counter()
        s = phasedp.solve(sc, backend="cpu")
        py = time.perf_counter() - a
        pt = s.summary["timings_s"]
        print(f"{n}²: CLI cone+solve+rollout {cli:.3f} s (solve {t['solve']:.3f}); Python phasedp.solve wall {py:.3f} s (engine's own phases {pt['cone']+pt['solve']+pt['rollout']:.3f}, solve {pt['solve']:.3f}); ratio {py/cli:.3f}", flush=True)
