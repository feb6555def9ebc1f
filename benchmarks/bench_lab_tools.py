"""What the lab's tools cost a run, and a picture of the Rerun view (``docs/rig.md``, "Rerun").

    .venv/bin/python benchmarks/bench_lab_tools.py [--out out/bench_lab_tools] [--only overhead,size,picture]
                                                   [--repeats 3] [--trials 10]

- ``overhead``: the kinematic control test (``paper_control_test``), ``--trials`` trials, run
  without a view, with ``--rerun-view save`` (the recording to file) and with ``--mcap`` too;
  each with the progress bar (the default) and with ``--quiet``; the median real-time factor
  of ``--repeats`` runs (``summary.json``'s ``performance``) and its change against no view.
- ``size``: the sizes of the bag and the recording per simulated minute.
- ``picture``: ``paper_obstacle_tracking_rendered`` (8 s) with ``--rerun-view serve``, its
  recording served again and opened in headless Chromium (DevTools protocol), screenshot to
  ``docs/img/rerun_tracking.png``.

Not a test: times depend on the machine. Writes ``bench_lab_tools.json``.
"""

import argparse
import asyncio
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


def simulate(out: Path, *args) -> dict:
    cmd = [PY, "-m", "softarm_drake.simulate", "--out", str(out), *map(str, args)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {proc.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def overhead(tmp: Path, trials: int, repeats: int) -> dict:
    variants = {
        "no view": [],
        "--rerun-view save": ["--rerun-view", "save"],
        "--rerun-view save --mcap": ["--rerun-view", "save", "--mcap", tmp / "run.mcap"],
    }
    out = {}
    for quiet in (False, True):
        label = "quiet" if quiet else "progress bar"
        rows = {}
        for variant, extra in variants.items():
            rtf = []
            for r in range(repeats):
                s = simulate(tmp / f"o{r}", "--trials", trials, *(["--quiet"] if quiet else []), *extra)
                rtf.append(s["performance"]["realtime_factor"])
            rows[variant] = {"realtime_factor": statistics.median(rtf), "runs": rtf}
            print(
                f"{label:13s} {variant:26s} real-time factor {rows[variant]['realtime_factor']:.1f}",
                flush=True,
            )
        base = rows["no view"]["realtime_factor"]
        for row in rows.values():
            row["overhead_pct"] = 100.0 * (base / row["realtime_factor"] - 1.0)
        out[label] = rows
    return out


def size(tmp: Path, trials: int) -> dict:
    s = simulate(tmp / "s", "--trials", trials, "--quiet", "--rerun-view", "save", "--mcap", tmp / "s.mcap")
    minutes = s["performance"]["simulated_time_s"] / 60
    return {
        "simulated_min": minutes,
        "mcap_mb_per_min": (tmp / "s.mcap").stat().st_size / 1e6 / minutes,
        "rrd_mb_per_min": (tmp / "s" / "run.rrd").stat().st_size / 1e6 / minutes,
    }


async def _screenshot(ws_url: str, url: str, path: Path, wait_s: float) -> None:
    import base64

    from tornado.websocket import websocket_connect

    ws = await websocket_connect(ws_url, max_message_size=64 << 20)
    calls = [
        (
            "Emulation.setDeviceMetricsOverride",
            {"width": 1600, "height": 900, "deviceScaleFactor": 1, "mobile": False},
        ),
        ("Page.navigate", {"url": url}),
    ]
    for i, (method, params) in enumerate(calls):
        ws.write_message(json.dumps({"id": i + 1, "method": method, "params": params}))
    await asyncio.sleep(wait_s)
    ws.write_message(json.dumps({"id": 99, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
    while True:
        msg = json.loads(await ws.read_message())
        if msg.get("id") == 99:
            path.write_bytes(base64.b64decode(msg["result"]["data"]))
            break
    ws.close()


def picture(tmp: Path, path: Path, wait_s: float = 40.0) -> dict:
    sys.path.insert(0, str(REPO))
    from softarm_drake.viz.rerun_view import free_port, serve_file

    s = simulate(
        tmp / "p",
        "--scenario",
        "paper_obstacle_tracking_rendered",
        "--duration",
        8,
        "--quiet",
        "--rerun-view",
        "save",
    )
    session = serve_file(tmp / "p" / "run.rrd")
    port = free_port()
    profile = Path(tempfile.mkdtemp(prefix="bench-chromium-"))
    chrome = subprocess.Popen(
        ["chromium", "--headless", "--no-sandbox", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--use-angle=swiftshader", f"--remote-debugging-port={port}",
         f"--user-data-dir={profile}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        pages = None
        deadline = time.monotonic() + 60
        while pages is None and time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    pages = [p for p in json.loads(r.read()) if p.get("type") == "page"]
            except OSError:
                time.sleep(0.3)
        path.parent.mkdir(parents=True, exist_ok=True)
        asyncio.run(_screenshot(pages[0]["webSocketDebuggerUrl"], session.viewer_url, path, wait_s))
    finally:
        chrome.kill()
        session.discard()
        shutil.rmtree(profile, ignore_errors=True)
    return {"file": str(path.relative_to(REPO)), "scenario": s["scenario"], "viewer_url": session.viewer_url}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_lab_tools")
    p.add_argument("--only", default="overhead,size,picture")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--trials", type=int, default=10)
    args = p.parse_args()
    only = set(args.only.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench-lab-"))
    result = {}
    try:
        if "overhead" in only:
            result["overhead"] = overhead(tmp, args.trials, args.repeats)
        if "size" in only:
            result["size"] = size(tmp, args.trials)
            print(json.dumps(result["size"]), flush=True)
        if "picture" in only:
            result["picture"] = picture(tmp, REPO / "docs" / "img" / "rerun_tracking.png")
            print(result["picture"], flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    (args.out / "bench_lab_tools.json").write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
