"""Drives the live view in a real headless Chromium through ChromeDriver (the W3C WebDriver
protocol over HTTP, with nothing but the standard library), for tests/fleet/view.rs.

    view_browser.py URL --screenshot FILE [--robots N] [--award CMD...]

Loads the page, waits until it draws N arms with data, reads the formation error and the
sim time, waits until both have moved on, then (with --award) runs the award command (its
`{from}` replaced by a start 1.5 s of sim time ahead of the page's clock) and waits until the
robots shown as tracking J(t) change. Writes the screenshot and prints one JSON line of what
it saw. Every wait is bounded; ChromeDriver and its browser are killed on every way out.
"""

import argparse
import base64
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

CHROMIUM_FLAGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-dev-shm-usage", "--window-size=1280,1000",
]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def which(*names):
    for n in names:
        p = shutil.which(n)
        if p:
            return p
    return None


class Driver:
    def __init__(self):
        driver = which("chromedriver")
        browser = which("chromium", "chromium-browser", "google-chrome")
        if not driver or not browser:
            sys.exit(f"chromedriver ({driver}) and chromium ({browser}) are needed: apt-get install chromium chromium-driver")
        self.port = free_port()
        self.profile = tempfile.mkdtemp(prefix="view-browser-")
        self.proc = subprocess.Popen([driver, f"--port={self.port}"], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        self.base = f"http://127.0.0.1:{self.port}"
        deadline = time.time() + 20
        while True:
            try:
                if self.call("GET", "/status")["value"]["ready"]:
                    break
            except (OSError, urllib.error.URLError, KeyError):
                pass
            if time.time() > deadline:
                raise SystemExit("chromedriver did not answer within 20 s")
            time.sleep(0.1)
        caps = {"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": browser, "args": CHROMIUM_FLAGS + [f"--user-data-dir={self.profile}"]}}}}
        # Starting Chromium beside a running fleet on 2 busy cores took over 30 s once (CI).
        self.session = self.call("POST", "/session", caps, timeout=180)["value"]["sessionId"]

    def call(self, method, path, body=None, timeout=60):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                return json.loads(r.read())
        except urllib.error.HTTPError as e:
            raise SystemExit(f"webdriver {method} {path}: {e.code} {e.read()[:500]!r}")

    def s(self, method, path, body=None):
        return self.call(method, f"/session/{self.session}{path}", body)["value"]

    def js(self, script):
        return self.s("POST", "/execute/sync", {"script": script, "args": []})

    def close(self):
        try:
            if getattr(self, "session", None):
                self.call("DELETE", f"/session/{self.session}", timeout=10)
        except BaseException:
            pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


def wait(what, timeout, f):
    deadline = time.time() + timeout
    while True:
        v = f()
        if v:
            return v
        if time.time() > deadline:
            raise SystemExit(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--screenshot", required=True)
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--award", nargs=argparse.REMAINDER, help="command to run, {from} = a start ahead of now")
    a = ap.parse_args()
    d = Driver()
    try:
        d.s("POST", "/url", {"url": a.url})
        state = lambda: d.js("return window.fleetView ? JSON.parse(JSON.stringify(window.fleetView)) : null")
        first = wait(f"{a.robots} arms with data", 60,
                     lambda: (lambda v: v if v and v["armsWithData"] == a.robots and v["error"] is not None else None)(state()))
        drawn = d.js("return document.getElementById('arms').dataset.count")
        moved = wait("the formation error and the sim time to move on", 60,
                     lambda: (lambda v: v if v["t"] > first["t"] + 0.5 and v["error"] != first["error"] else None)(state()))
        out = {"arms_drawn": int(drawn), "first": first, "moved": moved}
        if a.award:
            start = math.ceil(moved["t"] + 1.5)
            cmd = [x.replace("{from}", str(start)) for x in a.award]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
            if r.returncode != 0:
                raise SystemExit(f"the award {cmd} failed: {r.stderr}")
            before = moved["tracking"]
            after = wait("the tracking robots shown to change", 90,
                         lambda: (lambda v: v if v["t"] > start and v["tracking"] != before else None)(state()))
            out.update(award_from=start, tracking_before=before, tracking_after=after["tracking"], after=after)
        png = base64.b64decode(d.s("GET", "/screenshot"))
        with open(a.screenshot, "wb") as f:
            f.write(png)
        out["screenshot_bytes"] = len(png)
        out["title"] = d.s("GET", "/title")
        print(json.dumps(out))
    finally:
        d.close()


if __name__ == "__main__":
    main()
