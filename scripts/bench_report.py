"""Report-page benchmark: write each folder's report.html and open it in headless Chromium.

    python scripts/bench_report.py RUN_DIR [RUN_DIR ...] [--repeats 3] [--screenshot PNG]

Each RUN_DIR is a run folder of optimize or simulate, or a compare folder. Writes DIR/report.html
(overwriting it), then loads it ``--repeats`` times in a fresh headless Chromium each (the network
off, as a page mailed to a colleague opens) and measures the time from the request to the first
drawn frame, and one slider step (the drones moved and the scene repainted). Prints one JSON
object: per page its bytes, drones, panels, frames, write time, the median load and slider times,
console errors and requests to any host. ``--screenshot`` saves the first page as the browser drew
it (the README's picture). Needs chromium and chromium-driver (Debian) and selenium.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _browser  # noqa: E402

from rhf_opt.interop.report import report  # noqa: E402

_STEP = (
    "const done = arguments[arguments.length - 1]; const t0 = performance.now();"
    "const s = document.querySelector('#panel-0 .slider'); s.value = Math.floor(s.max / 2);"
    "s.dispatchEvent(new Event('input'));"
    "requestAnimationFrame(() => requestAnimationFrame(() => done(performance.now() - t0)));"
)


def measure(folder: Path, repeats: int, screenshot: Path | None) -> dict:
    info = report(folder, force=True)
    loads, steps, errors, requests = [], [], [], []
    for r in range(repeats):
        with _browser.browser() as driver:  # a fresh profile: no code cache from the last load
            loaded = _browser.open_report(driver, info["file"])
            loads.append(loaded["load_s"])
            errors += loaded["errors"]
            requests += loaded["requests"]
            steps.append(driver.execute_async_script(_STEP) / 1000)
            if screenshot is not None and r == 0:
                driver.execute_script("document.querySelector('#panel-0').scrollIntoView()")
                screenshot.parent.mkdir(parents=True, exist_ok=True)
                driver.save_screenshot(str(screenshot))
                screenshot = None
    return {
        "dir": str(folder),
        "bytes": info["bytes"],
        "mb": round(info["bytes"] / 2**20, 2),
        "drones": info["drones"],
        "panels": info["panels"],
        "frames": info["frames"],
        "write_s": round(info["wall_time_s"], 3),
        "load_s": round(statistics.median(loads), 3),
        "load_s_all": [round(x, 3) for x in loads],
        "slider_step_s": round(statistics.median(steps), 3),
        "console_errors": errors,
        "requests": requests,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--screenshot", type=Path, default=None)
    args = ap.parse_args()
    why = _browser.available()
    if why is not None:
        sys.exit(f"bench_report: {why}")
    t0 = time.perf_counter()
    pages = [measure(d, args.repeats, args.screenshot if i == 0 else None) for i, d in enumerate(args.dirs)]
    print(json.dumps({"pages": pages, "repeats": args.repeats, "wall_time_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main()
