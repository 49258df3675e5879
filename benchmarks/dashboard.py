"""``animat dashboard``'s cost: idle CPU, a fast run's pace on the page, and open pages against a run.

Usage: python benchmarks/dashboard.py [--generations N] [--pages P] [--rounds K] [--idle S]
Needs headless Chromium (Debian's chromium and chromium-driver) and selenium. On a router with 2
workers and one dashboard following it, prints:
- the dashboard's CPU (% of one core) over S s with nothing changing, with 1 and with P pages open;
- a Mich1 run of N generations on corridor (one trial a generation, so many generations a second)
  watched by 1 page: how far behind the run the page's generation count was (median and largest lag
  over samples every 0.1 s, in generations and in s at the run's pace) and how long after the run's
  end the page showed its last generation;
- the same run with no page and with P pages open (the browser on this machine too), alternated K
  rounds (A B, then B A): generations a second, the ratio with / without (median and range), and
  the dashboard's CPU during the runs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.service import Service

from coordinator.evaluation.launch import free_loopback_port, stop_processes

GENERATION = (
    "const t = Bokeh.documents[0].get_model_by_name('summary').text;"
    "const m = t.match(/generation <b>(\\d+)<\\/b>/); return m ? Number(m[1]) : -1;"
)


OPTIONS = "return Bokeh.documents[0].get_model_by_name('run_select').options"


def animat(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli", *map(str, args)], stdout=subprocess.PIPE, text=True
    )


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def idle_cpu(pid: int, seconds: float) -> float:
    """% of one core process ``pid`` used over ``seconds``."""
    c0, t0 = cpu_seconds(pid), time.monotonic()
    time.sleep(seconds)
    return 100 * (cpu_seconds(pid) - c0) / (time.monotonic() - t0)


def timed_run(out: Path, generations: int, net: tuple, page=None) -> tuple[float, list, float | None]:
    """(generations a second, [(lag in generations)], s from the run's end to the page's last
    generation or None) of one Mich1 run; the lag is sampled on ``page`` if given."""
    proc = animat("evolve", "--algorithm", "mich1", "--maze", "corridor", "--generations", generations,
                  "--quiet", *net, "--out", out)  # fmt: skip
    lags: list[int] = []
    log = out / "generations.jsonl"

    def sample() -> None:
        pick = f"Bokeh.documents[0].get_model_by_name('run_select').value = '{out.name}'"
        while proc.poll() is None and out.name not in page.execute_script(OPTIONS):
            time.sleep(0.05)
        page.execute_script(pick)  # as a user picks the run
        while proc.poll() is None:
            shown = page.execute_script(GENERATION)
            try:
                done = log.read_bytes().count(b"\n")
            except FileNotFoundError:
                done = 0
            if shown >= 0 and done > 0:
                lags.append(max(0, done - 1 - shown))
            time.sleep(0.1)

    sampler = threading.Thread(target=sample) if page is not None else None  # run ids: the names here
    if sampler:
        sampler.start()
    proc.wait()
    ended = time.monotonic()
    caught = None
    if sampler:
        sampler.join()
        while page.execute_script(GENERATION) != generations - 1 and time.monotonic() - ended < 30:
            time.sleep(0.05)
        caught = time.monotonic() - ended
    records = [json.loads(line) for line in log.read_text().splitlines()]
    pace = (len(records) - 1) / (records[-1]["elapsed"] - records[0]["elapsed"])
    return pace, lags, caught


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=1000)
    parser.add_argument("--pages", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--idle", type=float, default=20.0)
    args = parser.parse_args()
    router = f"tcp/127.0.0.1:{free_loopback_port()}"
    ns = f"bench{uuid.uuid4().hex[:6]}"
    net = ("--connect", router, "--namespace", ns)
    procs = [animat("router", "--listen", router)]
    procs[0].stdout.readline()
    procs += [animat("worker", *net, "--quiet") for _ in range(2)]
    dashboard = animat("dashboard", *net, "--port", free_loopback_port())
    procs.append(dashboard)
    url = dashboard.stdout.readline().split()[2]
    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium")
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu"):
        options.add_argument(arg)
    browser = webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver")))
    tmp = Path(tempfile.mkdtemp(prefix="animat-dashboard-bench-"))
    try:
        browser.get(url)
        time.sleep(5)
        print(f"idle, 1 page: dashboard CPU {idle_cpu(dashboard.pid, args.idle):.2f} % of one core")
        timed_run(tmp / "warm", 20, net)  # the workers' kernels loaded
        pace, lags, caught = timed_run(tmp / "keep-up", args.generations, net, browser)
        print(
            f"1 page, mich1 corridor at {pace:.0f} generations/s: the page behind the run by "
            f"{statistics.median(lags):.0f} generations ({statistics.median(lags) / pace:.2f} s) median, "
            f"{max(lags)} ({max(lags) / pace:.2f} s) at most; the last generation shown {caught:.2f} s "
            "after the run's end"
        )
        for _ in range(args.pages - 1):
            browser.switch_to.new_window("tab")
            browser.get(url)
        time.sleep(5)
        print(
            f"idle, {args.pages} pages: dashboard CPU {idle_cpu(dashboard.pid, args.idle):.2f} % of one core"
        )
        paces: dict[bool, list[float]] = {False: [], True: []}
        busy: dict[bool, list[float]] = {False: [], True: []}
        for k in range(args.rounds):
            for with_pages in (False, True) if k % 2 == 0 else (True, False):
                for tab in browser.window_handles:
                    browser.switch_to.window(tab)
                    browser.get(url if with_pages else "about:blank")
                time.sleep(5)  # the pages' documents made, or discarded (after ~2 s)
                c0, t0 = cpu_seconds(dashboard.pid), time.monotonic()
                pace, _, _ = timed_run(tmp / f"r{k}{with_pages}", args.generations, net)
                busy[with_pages].append(100 * (cpu_seconds(dashboard.pid) - c0) / (time.monotonic() - t0))
                paces[with_pages].append(pace)
        ratios = sorted(v / a for v, a in zip(paces[True], paces[False]))
        alone, viewed = paces[False], paces[True]
        print(
            f"mich1 corridor, {args.generations} generations: no page {statistics.median(alone):.0f} "
            f"generations/s [{min(alone):.0f}-{max(alone):.0f}], {args.pages} pages "
            f"{statistics.median(viewed):.0f} [{min(viewed):.0f}-{max(viewed):.0f}]; with / without "
            f"{statistics.median(ratios):.3f} [{ratios[0]:.3f}-{ratios[-1]:.3f}]; dashboard CPU "
            f"{statistics.median(busy[False]):.1f} % and {statistics.median(busy[True]):.1f} % of one core"
        )
    finally:
        browser.quit()
        stop_processes(procs)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
