"""STOP, timed end to end: a click in a real browser to the first zero Twist on the base's cmd_vel.

Starts ``activetrack fake-hsr`` and ``activetrack run --ros`` (dashboard on a free port) in
two more processes on a private ROS domain (discovery on this machine only), and connects a
headless Chromium with two pages: one operator holds teleop "Turn left" (the pointer stays down
on the button, so the browser sends its hold ticks), the other clicks STOP, waits for the stop,
clicks Resume and waits until the base turns again, ``--clicks`` times. An rclpy subscriber in
this process, independent of both (SensorDataQoS, as the HSR's base subscribes), timestamps
every Twist on ``/omni_base_controller/cmd_vel``.

The latency of one click is from just before the bench presses the mouse button (low-level
mouse events, the pointer already resting on STOP) to the arrival of the first zero Twist of the
stop, while the base was moving; the zero that began the stop is the first one after the last
moving Twist (a teleop tick that arrives late can zero the base for a moment before the click
takes effect). Also printed, from a capture listener on the page: the same to the click event's
own timestamp (when the browser received the release, before its renderer got to it) and to the
moment the page handled the click (and sent it to the server), and the load average, since the
figures depend on what else runs on the machine.

Usage::

    python bench/stop_latency.py [--clicks 50] [--compositing gpu|software] [--domain N] [--chromium /usr/bin/chromium]

Exit status 0 when every click got its zero Twist, 1 otherwise; the goal (p95 < 100 ms) is
reported, not enforced.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from hsr_bridge.ros.spinning import SpinningNode

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "assets" / "fake_hsr_params.yaml"
COMMON_ARGS = [
    "--no-sandbox", "--use-gl=angle", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]
COMPOSITING_ARGS = {
    # SwiftShader (software GL) for WebGL and for the compositor, as a browser with a GPU composites
    "gpu": ["--use-angle=swiftshader", "--ignore-gpu-blocklist"],
    # SwiftShader for WebGL only, the page composited in software (Chromium's default without a GPU):
    # every frame the 3D view's pixels are read back on the page's main thread, which waits there
    # until the GPU process has drawn the frame
    "software": ["--use-angle=swiftshader-webgl"],
}
GOAL_P95_S = 0.100


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench/stop_latency.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--clicks", type=int, default=50, help="STOP clicks to time (default 50)")
    p.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: from the process id, 1..100)")
    p.add_argument("--chromium", default=os.environ.get("ACTIVETRACK_CHROMIUM", "/usr/bin/chromium"))
    p.add_argument("--seed", type=int, default=4)
    p.add_argument("--compositing", choices=tuple(COMPOSITING_ARGS), default="gpu",
                   help="how the browser composites the page (default gpu: SwiftShader for WebGL and compositing)")
    return p


def _percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    k = (len(s) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


class TwistClock(SpinningNode):
    """Arrival time (time.time()) and value of every Twist on the topic, from this process's own node."""

    def __init__(self, topic: str, domain: int) -> None:
        from geometry_msgs.msg import Twist
        from rclpy.qos import qos_profile_sensor_data

        super().__init__("stop_latency", domain_id=domain)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self.twists: list[tuple[float, bool]] = []

        def on_twist(m: Twist) -> None:
            now = time.time()
            with self._cond:
                self.twists.append((now, bool(m.linear.x or m.linear.y or m.angular.z)))
                self._cond.notify_all()

        self.node.create_subscription(Twist, topic, on_twist, qos_profile_sensor_data)

    def wait(self, pred, timeout_s: float):
        """The first (t, moving) twist for which ``pred`` holds, waiting up to ``timeout_s``; None on timeout."""
        deadline = time.time() + timeout_s
        with self._cond:
            i = 0
            while True:
                while i < len(self.twists):
                    if pred(self.twists[i]):
                        return self.twists[i]
                    i += 1
                left = deadline - time.time()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def stopped_after(self, t0: float, *, settle_s: float, timeout_s: float):
        """The zero twist that began the stop after ``t0``: the first zero after the last moving twist,
        once ``settle_s`` has passed without a moving one (a zero that motion followed, e.g. the teleop
        released for a moment by a late hold tick, is not the latched stop); None after ``timeout_s``."""
        deadline = t0 + timeout_s
        while time.time() < deadline:
            with self._lock:
                after = [tw for tw in self.twists if tw[0] >= t0]
            last_moving = max((tw[0] for tw in after if tw[1]), default=t0)
            zero = next((tw for tw in after if not tw[1] and tw[0] >= last_moving), None)
            if zero is not None and time.time() - last_moving >= settle_s and time.time() - zero[0] >= settle_s:
                return zero
            time.sleep(0.02)
        return None

    def moving_now(self, max_age_s: float = 0.15) -> bool:
        with self._lock:
            return bool(self.twists) and self.twists[-1][1] and time.time() - self.twists[-1][0] <= max_age_s


def _reader(proc: subprocess.Popen, lines: list[str]) -> None:
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": 900, "height": 650})
    page.goto(url)
    page.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=90_000, polling=100)
    return page


def _centre(locator) -> tuple[float, float]:
    locator.wait_for(state="visible", timeout=30_000)
    box = locator.bounding_box()
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2


def _resume(button, clock: TwistClock, tries: int = 4) -> bool:
    """Click Resume (waiting until nothing covers it) until the base turns again; True once it does."""
    for _ in range(tries):
        t = time.time()
        button.click(timeout=10_000)
        if clock.wait(lambda tw, t=t: tw[0] >= t and tw[1], 5.0) is not None:
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.clicks < 1:
        print("stop_latency: --clicks must be >= 1", file=sys.stderr)
        return 2
    if not Path(args.chromium).exists():
        print(f"stop_latency: chromium not found at {args.chromium} (apt-get install chromium)", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    domain = args.domain if args.domain is not None else 1 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    cli = [sys.executable, "-m", "webui.cli"]
    fake = subprocess.Popen(cli + ["fake-hsr", "--world", "lab", "--scenario", "occlusion", "--seed", str(args.seed)],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = subprocess.Popen(cli + ["run", "--ros", "--params", str(PARAMS), "--world", "lab", "--port", "0", "--seed", str(args.seed)],
                           cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=_reader, args=(run, lines), daemon=True).start()
    from hsr_bridge.ros.params import load_params

    clock = TwistClock(load_params(PARAMS).topics.cmd_vel, domain)
    latencies: list[float] = []
    from_event: list[float] = []
    from_handler: list[float] = []
    missed = repressed = 0
    try:
        deadline = time.time() + 90
        url = None
        while url is None and time.time() < deadline and run.poll() is None:
            url = next((ln.split("dashboard at ", 1)[1].strip() for ln in lines if "dashboard at " in ln), None)
            time.sleep(0.1)
        if url is None:
            print("stop_latency: `activetrack run` never served its dashboard:\n" + "\n".join(lines[-30:]), file=sys.stderr)
            return 1
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=args.chromium, args=COMMON_ARGS + COMPOSITING_ARGS[args.compositing],
                                        headless=True)
            holder, operator = _open(browser, url), _open(browser, url)
            # the holder: open the Teleop folder and keep the pointer down on "Turn left"
            holder.get_by_text("Teleop (hold to move)", exact=True).click()
            hx, hy = _centre(holder.get_by_role("button", name="Turn left", exact=True))
            holder.mouse.move(hx, hy)
            holder.mouse.down()
            # the operator: the browser's own click time of every STOP
            stop_button = operator.get_by_role("button", name="STOP", exact=True)
            resume_button = operator.get_by_role("button", name="Resume", exact=True)
            stop_xy = _centre(stop_button)
            operator.evaluate("""() => { window.__stopClicks = [];
                document.addEventListener('click', (e) => {
                  const b = e.target.closest('button');
                  if (b && b.innerText.trim() === 'STOP') window.__stopClicks.push([performance.timeOrigin + e.timeStamp, Date.now()]);
                }, true); }""")
            # `run` starts stopped: the first Resume releases it, and the held teleop turns the base
            resume_button.click()
            if clock.wait(lambda tw: tw[1], 60.0) is None:
                print("stop_latency: the base never moved after the first Resume\n" + "\n".join(lines[-30:]), file=sys.stderr)
                return 1
            rng = random.Random(0)
            for k in range(args.clicks):
                time.sleep(rng.uniform(0.2, 0.6))  # not in step with the agent's cycle or the publisher's timer
                t_ready, t_repress = time.time() + 20, time.time() + 3
                while not clock.moving_now() and time.time() < t_ready:  # moving right now, at the click
                    if time.time() > t_repress:  # the page dropped the hold (lost pointer capture): press again
                        holder.mouse.up()
                        holder.mouse.move(hx, hy)
                        holder.mouse.down()
                        repressed += 1
                        t_repress = time.time() + 3
                    time.sleep(0.005)
                if not clock.moving_now():
                    with clock._lock:
                        last = clock.twists[-1] if clock.twists else None
                    print(f"stop_latency: click {k}: the base is not moving; skipped (last Twist "
                          + ("never" if last is None else f"{time.time() - last[0]:.2f} s ago, {'moving' if last[1] else 'zero'}")
                          + f"; `activetrack run` {'alive' if run.poll() is None else f'exited {run.returncode}'}; its last "
                          f"lines: {[ln for ln in lines if 'websockets' not in ln][-6:]})", file=sys.stderr)
                    missed += 1
                    _resume(resume_button, clock)
                    continue
                stop_xy = _centre(stop_button)  # where STOP is now (the panel can reflow)
                operator.mouse.move(*stop_xy)  # the pointer is on STOP; the click is the press and release
                t0 = time.time()
                operator.mouse.down()
                operator.mouse.up()
                zero = clock.stopped_after(t0, settle_s=0.5, timeout_s=5.0)
                clicks = operator.evaluate("window.__stopClicks")
                handled = bool(clicks) and clicks[-1][0] / 1000.0 >= t0 - 0.01  # the page saw this click
                if zero is None:
                    with clock._lock:
                        seen = [(round(t - t0, 3), m) for t, m in clock.twists if t >= t0]
                    under = operator.evaluate("([x, y]) => { const e = document.elementFromPoint(x, y); "
                                              "return e ? e.tagName + ' ' + (e.innerText || '').slice(0, 30) : 'nothing'; }",
                                              list(stop_xy))
                    print(f"stop_latency: click {k}: the base did not stay stopped within 5 s: {len(seen)} twists, "
                          f"{sum(m for _, m in seen)} moving, first {seen[:3]}, last {seen[-3:]}; the page "
                          f"{'handled' if handled else 'never handled'} the click; under the pointer: {under!r}",
                          file=sys.stderr)
                    missed += 1
                else:
                    latencies.append(zero[0] - t0)
                    if handled:
                        from_event.append(zero[0] - clicks[-1][0] / 1000.0)
                        from_handler.append(zero[0] - clicks[-1][1] / 1000.0)
                _resume(resume_button, clock)
            holder.mouse.up()
            browser.close()
    finally:
        clock.close()
        for p in (run, fake):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (run, fake):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    if not latencies:
        print("stop_latency: no click timed", file=sys.stderr)
        return 1
    ms = [1000 * x for x in latencies]
    print(f"STOP click -> first zero Twist on cmd_vel (teleop held), {len(ms)} clicks ({missed} missed, teleop re-pressed "
          f"{repressed} times), {args.compositing} compositing, load average {load0:.2f} before, "
          f"{os.getloadavg()[0]:.2f} after, on {os.cpu_count()} CPUs:")
    print(f"  p50 {_percentile(ms, 0.5):.0f} ms   p95 {_percentile(ms, 0.95):.0f} ms   max {max(ms):.0f} ms   "
          f"(goal p95 < {1000 * GOAL_P95_S:.0f} ms: {'met' if _percentile(ms, 0.95) < 1000 * GOAL_P95_S else 'NOT met'})")
    for what, xs in (("from the click event's timestamp (the browser got the release)", from_event),
                     ("from the page's click handler (event dispatched, message sent)", from_handler)):
        if xs:
            bs = [1000 * x for x in xs]
            print(f"  {what}: p50 {_percentile(bs, 0.5):.0f} ms   p95 {_percentile(bs, 0.95):.0f} ms   "
                  f"max {max(bs):.0f} ms ({len(bs)} clicks)")
    return 0 if missed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
