#!/usr/bin/env python3
"""The supervisor in a real headless Chromium, over W3C WebDriver (Debian's chromedriver).

Starts, on loopback: the supervisor (zenoh listening on one TCP port, multicast scouting off),
N gateways on the in-process embedded bus with the simulated tractor (each with its own
slave_id, field origin and UDP port, telemetry on zenoh), and N master-sims running the FOLLOW
scenario against them. Then drives the page and checks:

1. one marker per vehicle (N masters + N slaves), and they move;
2. a chosen signal's chart (EEC1 engine speed of slave1) gets new points;
3. STOP ALL clicked without the login token is refused: no gateway leaves FOLLOW;
4. a wrong token is refused at login;
5. with the token, STOP ALL puts every gateway in the safe state within 1 s of the click:
   each gateway's own log line `disengaged: stop command` carries its clock `t`, compared
   with the click's time; and the page shows every STOP as confirmed (signed SS);
6. the audit trail (`--audit`, SQLite): the STOP ALL action by the token's identity, one
   confirmed outcome per slave naming the action, one release per slave with its reason; the
   page's history lists them; the refused (no token) STOPs are not in it; and after the
   supervisor is stopped, `supervisor --audit FILE --export csv` writes the same rows in order.

With --operator it runs the manager's commands instead (issue #23 item 2): one `master
--pose sim --operator operator1` with two roster slaves (slave1 30 m east of the master's start,
slave2 5 m east, at its FOLLOW slot) and a field boundary; the page, logged out, is refused
(401) and nothing moves; logged in, a GOTO picked on the map for slave1 is acknowledged
within 2 s, engages, and arrives; FOLLOW d = 5 m, gamma = 90 deg for slave2 engages and
holds its lateral error below 0.5 m within 60 s; a GOTO outside the boundary is refused with
its reason; the history lists every action in order with its outcome.

WebDriver is spoken directly (JSON over HTTP, the W3C protocol), so the test needs nothing
but python3 and the two Debian packages. Exit status 0 only when every check passed.
"""
import argparse
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

CHROME_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--window-size=1400,1000",
]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http(method, url, body=None, timeout=30):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method,
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            text = r.read().decode()
            return r.status, (json.loads(text) if text else None)
    except urllib.error.HTTPError as e:
        text = e.read().decode()
        try:
            return e.code, json.loads(text)
        except ValueError:
            return e.code, text
    except (urllib.error.URLError, ConnectionError) as e:
        return 0, str(e)


class WebDriver:
    def __init__(self, url):
        self.url = url
        self.sid = None

    def start(self, user_data_dir):
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": shutil.which("chromium") or "/usr/bin/chromium",
                "args": CHROME_ARGS + [f"--user-data-dir={user_data_dir}"],
            }}}}
        st, r = http("POST", f"{self.url}/session", caps, timeout=90)
        if st != 200:
            raise RuntimeError(f"WebDriver session: {st} {r}")
        self.sid = r["value"]["sessionId"]

    def cmd(self, method, path, body=None):
        st, r = http(method, f"{self.url}/session/{self.sid}{path}", body)
        if st != 200:
            raise RuntimeError(f"WebDriver {path}: {st} {r}")
        return r["value"]

    def get(self, url):
        self.cmd("POST", "/url", {"url": url})

    def js(self, script, *args):
        return self.cmd("POST", "/execute/sync", {"script": script, "args": list(args)})

    def find(self, css):
        v = self.cmd("POST", "/element", {"using": "css selector", "value": css})
        return next(iter(v.values()))

    def click(self, css):
        self.cmd("POST", f"/element/{self.find(css)}/click", {})

    def type(self, css, text):
        el = self.find(css)
        self.cmd("POST", f"/element/{el}/clear", {})
        self.cmd("POST", f"/element/{el}/value", {"text": text})

    def text(self, css):
        return self.cmd("GET", f"/element/{self.find(css)}/text")

    def drag(self, css, dx, dy, ex, ey):
        """Press at (dx, dy) from the element's centre, move to (ex, ey), release."""
        el = {"element-6066-11e4-a52e-4f735466cecf": self.find(css)}
        self.cmd("POST", "/actions", {"actions": [{
            "type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"},
            "actions": [
                {"type": "pointerMove", "duration": 0, "origin": el, "x": int(dx), "y": int(dy)},
                {"type": "pointerDown", "button": 0},
                {"type": "pointerMove", "duration": 150, "origin": el, "x": int(ex), "y": int(ey)},
                {"type": "pointerUp", "button": 0}]}]})
        self.cmd("DELETE", "/actions")

    def screenshot(self, path):
        import base64
        with open(path, "wb") as f:
            f.write(base64.b64decode(self.cmd("GET", "/screenshot")))

    def quit(self):
        if self.sid:
            try:
                http("DELETE", f"{self.url}/session/{self.sid}", timeout=10)
            except Exception:
                pass


def wait_for(what, fn, timeout_s):
    """Poll fn until it returns a true value; the value, or a failure naming `what`."""
    end = time.time() + timeout_s
    last = None
    while time.time() < end:
        try:
            last = fn()
            if last:
                return last
        except RuntimeError as e:
            last = e
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what} (last: {last!r})")


def proc_cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_mem_kb(pid, field):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def bench(wd, procs, seconds, n):
    """Telemetry rate and publish->page latency as the page saw them; supervisor CPU and RSS."""
    sup = next(p for name, p in procs if name == "supervisor")
    time.sleep(3.0)  # past start-up
    wd.js("window.view.latency = []; window.view.stateEvents = 0; window.view.events = 0;")
    c0, t0 = proc_cpu_s(sup.pid), time.time()
    time.sleep(seconds)
    c1, t1 = proc_cpu_s(sup.pid), time.time()
    v = wd.js("""const l = [...window.view.latency].sort((a, b) => a - b);
        const q = (x) => l[Math.min(l.length - 1, Math.floor(x * l.length))];
        return {n: l.length, p50: q(0.5), p99: q(0.99), max: l[l.length - 1],
                states: window.view.stateEvents, events: window.view.events};""")
    wall = t1 - t0
    print(f"BENCH vehicles: {n} gateways + {n} master-sims ({2 * n} publishers)")
    print(f"BENCH page: {v['n'] / wall / (2 * n):.2f} state samples/s per vehicle, "
          f"{v['events'] / wall:.1f} events/s in all (state + signals)")
    print(f"BENCH publish->page latency over {v['n']} samples: p50 {v['p50'] * 1e3:.1f} ms, "
          f"p99 {v['p99'] * 1e3:.1f} ms, max {v['max'] * 1e3:.1f} ms")
    print(f"BENCH supervisor CPU: {100 * (c1 - c0) / wall:.1f} % of one core over {wall:.0f} s; "
          f"RSS {proc_mem_kb(sup.pid, 'VmRSS') / 1024:.1f} MB (peak {proc_mem_kb(sup.pid, 'VmHWM') / 1024:.1f} MB)")


class OperatorDone(Exception):
    """The --operator checks ran (the pairs' checks are skipped)."""


# The operated fleet's field: the master's origin, 1 m east / north in degrees there.
ORIGIN = (43.0731, 141.3375)
M_LAT = 1.0 / 111_132.0
M_LON = 1.0 / (6_378_137.0 * math.cos(math.radians(ORIGIN[0])) * math.pi / 180.0)


def operator_checks(a, work, spawn, check, key, token, base, zep):
    """The manager's commands through the master; the WebDriver, for the caller to quit."""
    lat0, lon0 = ORIGIN
    # The field boundary: x in [-60, 120] m, y in [-60, 320] m about the master's start.
    ring = [(-60, -60), (120, -60), (120, 320), (-60, 320), (-60, -60)]
    field = {"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"kind": "boundary", "name": "test field"},
        "geometry": {"type": "Polygon", "coordinates": [[
            [lon0 + x * M_LON, lat0 + y * M_LAT] for x, y in ring]]}}]}
    field_file = os.path.join(work, "field.geojson")
    with open(field_file, "w") as f:
        json.dump(field, f)
    master_cfg = os.path.join(work, "master.toml")
    with open(master_cfg, "w") as f:
        f.write(f"[origin]\nlat_deg = {lat0}\nlon_deg = {lon0}\n")
    ports = []
    for i, east_m in ((1, 30.0), (2, 5.0)):
        cfg = os.path.join(work, f"gw{i}.toml")
        with open(cfg, "w") as f:
            f.write(f'[link]\nmaster_ids = ["master1"]\nslave_id = "slave{i}"\n'
                    f'supervisor_ids = ["supervisor1"]\n\n[origin]\n'
                    f'lat_deg = {lat0}\nlon_deg = {lon0 + east_m * M_LON:.9f}\n')
        port = free_port()
        ports.append(port)
        spawn(f"gateway{i}", [f"{a.bin}/gateway", "--key", key, "--config", cfg,
                              "--listen", f"127.0.0.1:{port}", "--telemetry",
                              "--zenoh-connect", zep, "--zenoh-no-multicast"])
    spawn("master1", [f"{a.bin}/master", "--pose", "sim", "--scenario", "follow",
                      "--config", master_cfg, "--key", key,
                      "--target", f"127.0.0.1:{ports[0]}", "--also-target", f"127.0.0.1:{ports[1]}",
                      "--slave", "slave1", "--slave", "slave2", "--operator", "operator1",
                      "--field", field_file, "--telemetry",
                      "--zenoh-connect", zep, "--zenoh-no-multicast"])
    ud = os.path.join(work, "chromium-profile")
    os.mkdir(ud)
    dport = free_port()
    spawn("chromedriver", [shutil.which("chromedriver") or "/usr/bin/chromedriver", f"--port={dport}"])
    wd = WebDriver(f"http://127.0.0.1:{dport}")
    wait_for("chromedriver", lambda: http("GET", f"{wd.url}/status")[0] == 200, 30)
    wd.start(ud)
    wd.get(base + "/")
    keys = {"fleet1/master1", "fleet1/slave1", "fleet1/slave2"}
    markers_js = "return window.view ? window.view.markers : {}"
    wait_for("3 markers", lambda: set(wd.js(markers_js)) == keys or None, 90)
    wait_for("the master's command board", lambda: wd.js(
        "return window.view.boards && Object.keys(window.view.boards).length > 0"), 30)
    wait_for("the field map", lambda: wd.js(
        "return window.view.fields && Object.keys(window.view.fields).length > 0"), 30)
    life = lambda k: wd.js(f"return window.view.life['{k}'] || null")
    gate = lambda k: wd.js(markers_js)[k]["gate"]
    card = lambda k: f".card[data-key='{k}']"

    # 1. Logged out: every command refused (401), nothing moves.
    m0 = wd.js(markers_js)
    wd.click(card("fleet1/slave2") + " button.follow")
    wait_for("the refusal", lambda: (life("fleet1/slave2") or {}).get("phase") == "refused", 10)
    st, _ = http("POST", f"{base}/api/command",
                 {"target": "fleet1/slave1", "command": {"kind": "follow", "distance_m": 5, "angle_deg": 90}})
    check(st == 401, f"POST /api/command without a token: {st}")
    time.sleep(1.5)
    m1 = wd.js(markers_js)
    still = {k: round(math.hypot(m1[k]["x"] - m0[k]["x"], m1[k]["y"] - m0[k]["y"]), 3)
             for k in ("fleet1/slave1", "fleet1/slave2")}
    check(all(d < 0.05 for d in still.values()) and all(
        m1[k]["gate"] != "engaged" for k in still),
        f"logged out: refused on the page ({life('fleet1/slave2').get('reason')}), the slaves do not move: {still} m")

    # 2. Log in; FOLLOW d = 5 m, gamma = 90 deg (abreast right) for slave2.
    wd.type("#token", token)
    wd.click("#login")
    wait_for("login", lambda: "logged in" in wd.text("#auth-status"), 10)
    wd.type(card("fleet1/slave2") + " .f-d", "5")
    wd.type(card("fleet1/slave2") + " .f-g", "90")
    t_follow = time.time()
    wd.click(card("fleet1/slave2") + " button.follow")
    l2 = wait_for("FOLLOW engaged", lambda: (lambda l: l if l and l.get("phase") in ("engaged", "refused", "failed", "disengaged") else None)(
        life("fleet1/slave2")), 20)
    check(l2.get("phase") == "engaged" and l2.get("ack_s", 99) <= 2.0,
          f"FOLLOW slave2: {l2.get('phase')}, acknowledged +{l2.get('ack_s')} s, engaged +{l2.get('engaged_s')} s")

    # 3. GOTO slave1 picked on the map: press 15 m north of it, drag north for the heading.
    wd.click(card("fleet1/slave1") + " button.pick")
    t = wd.js("return window.view.mapT")
    s1 = wd.js(markers_js)["fleet1/slave1"]
    want = (s1["x"], s1["y"] + 15.0)
    dx, dy = (want[0] - t["cx"]) * t["scale"], -(want[1] - t["cy"]) * t["scale"]
    wd.drag("#map", dx, dy, dx, dy - 40)
    lat = float(wd.js(f"return document.querySelector(\"{card('fleet1/slave1')} .g-lat\").value") or "nan")
    hdg = float(wd.js(f"return document.querySelector(\"{card('fleet1/slave1')} .g-hdg\").value") or "nan")
    check(abs(hdg) < 5 or abs(hdg - 360) < 5, f"the map drag set the heading north: {hdg}°")
    if a.screenshot:
        wd.screenshot(a.screenshot)
    wd.click(card("fleet1/slave1") + " button.goto")
    l1 = wait_for("GOTO acknowledged", lambda: (lambda l: l if l and l.get("phase") not in ("sending", "sent") else None)(
        life("fleet1/slave1")), 10)
    check(l1.get("ack_s") is not None and l1["ack_s"] <= 2.0,
          f"GOTO slave1 (lat {lat:.7f}): the page shows acknowledged +{l1.get('ack_s')} s (<= 2 s)")
    l1 = wait_for("GOTO engaged", lambda: (lambda l: l if l and l.get("phase") in ("engaged", "arrived", "disengaged", "refused", "failed") else None)(
        life("fleet1/slave1")), 10)
    check(l1.get("engaged_s") is not None, f"GOTO slave1 engaged +{l1.get('engaged_s')} s")
    if a.screenshot:
        time.sleep(3)
        wd.screenshot(a.screenshot.replace(".png", "-in-flight.png"))
    l1 = wait_for("GOTO arrived", lambda: (lambda l: l if l and l.get("phase") in ("arrived", "disengaged", "failed") else None)(
        life("fleet1/slave1")), 90)
    s1b = wd.js(markers_js)["fleet1/slave1"]
    moved = math.hypot(s1b["x"] - s1["x"], s1b["y"] - s1["y"])
    check(l1.get("phase") == "arrived",
          f"GOTO slave1: {l1.get('phase')} +{l1.get('end_s')} s ({l1.get('reason')}), {moved:.1f} m driven")

    # 4. slave2's lateral error below 0.5 m within 60 s of its FOLLOW.
    def lateral_ok():
        e = wd.js("return window.view.vehicles['fleet1/slave2'].state.lateral_error_m")
        return e if e is not None and abs(e) < 0.5 and gate("fleet1/slave2") == "engaged" else None
    try:
        e = wait_for("slave2's lateral error < 0.5 m", lateral_ok, max(1.0, 60 - (time.time() - t_follow)))
        check(True, f"FOLLOW slave2: lateral error {e:.3f} m < 0.5 m, {time.time() - t_follow:.0f} s after the click")
    except AssertionError as ex:
        check(False, f"FOLLOW slave2: {ex}")

    # 5. A GOTO outside the field boundary: refused with its reason, in the page.
    wd.type(card("fleet1/slave1") + " .g-lat", f"{lat0 + 600 * M_LAT:.7f}")
    wd.type(card("fleet1/slave1") + " .g-lon", f"{lon0 + 30 * M_LON:.7f}")
    wd.click(card("fleet1/slave1") + " button.goto")
    l1 = wait_for("the boundary refusal", lambda: (lambda l: l if l and l.get("phase") in ("refused", "failed") else None)(
        life("fleet1/slave1")), 10)
    # The card is redrawn every 100 ms: wait for it to show the refusal.
    try:
        shown = wait_for("the refusal on the card", lambda: (lambda t: t if "outside the field boundary" in t else None)(
            wd.text(card("fleet1/slave1") + " .life")), 5)
    except AssertionError:
        shown = wd.text(card("fleet1/slave1") + " .life")
    check(l1.get("phase") == "refused" and "outside the field boundary" in (l1.get("reason") or "")
          and "outside the field boundary" in shown, f"GOTO outside the boundary refused: {shown!r}")

    # 6. The history: every action in order with its outcome.
    wd.js("refreshHistory();")
    def trail():
        st, rows = http("GET", f"{base}/api/audit")
        acts = [r for r in rows if r["kind"] in ("action", "outcome")] if st == 200 else []
        return acts if len(acts) >= 6 else None
    acts = wait_for("the audit trail", trail, 10)
    got = [(r["kind"], r["what"].split(" ")[0], r["vehicle"], r["outcome"].split(" ")[0]) for r in acts]
    want_rows = [("action", "FOLLOW", "fleet1/slave2", "sent"), ("outcome", "FOLLOW", "fleet1/slave2", "accepted"),
                 ("action", "GOTO", "fleet1/slave1", "sent"), ("outcome", "GOTO", "fleet1/slave1", "accepted"),
                 ("action", "GOTO", "fleet1/slave1", "sent"), ("outcome", "GOTO", "fleet1/slave1", "refused:")]
    check(got == want_rows, f"audit: every action in order with its outcome: {got}")
    ids = [r["id"] for r in acts]
    shown = wait_for("the page's history", lambda: (lambda h: h if h and h.get("kept") and len(h["rows"]) >= len(ids) else None)(
        wd.js("return window.view.history")), 10)
    check([r["id"] for r in shown["rows"] if r["kind"] != "release"] == ids, "page: the history lists every action in order")
    rel = [r for r in shown["rows"] if r["kind"] == "release"]
    check(any(r["vehicle"] == "fleet1/slave1" and r["outcome"] == "GOTO target reached" for r in rel),
          f"audit: slave1's arrival is a release with its reason: {[(r['vehicle'], r['outcome']) for r in rel]}")
    return wd


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release")
    ap.add_argument("--vehicles", type=int, default=3)
    ap.add_argument("--screenshot", default=None, help="also save a screenshot of the page here")
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
    ap.add_argument("--operator", action="store_true",
                    help="the manager's commands through one master (GOTO, FOLLOW, refusals)")
    ap.add_argument("--bench", type=float, default=0.0,
                    help="measure for this many seconds (rates, publish->page latency, the "
                         "supervisor's CPU and memory) instead of the STOP checks")
    a = ap.parse_args()
    n = a.vehicles
    work = tempfile.mkdtemp(prefix="supervisor-test-")
    procs = []
    fails = []
    wd = None
    audit_ids = None
    audit_db = None

    def spawn(name, argv):
        log = open(os.path.join(work, f"{name}.log"), "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        procs.append((name, p))
        return p

    def check(ok, what):
        print(("PASS " if ok else "FAIL ") + what, flush=True)
        if not ok:
            fails.append(what)

    try:
        key = os.path.join(work, "link.key")
        subprocess.run([f"{a.bin}/keygen", "--out", key], check=True, stdout=subprocess.DEVNULL)
        token = "tok-" + os.urandom(12).hex()
        token_file = os.path.join(work, "token")
        with open(token_file, "w") as f:
            f.write(token + "\n")
        os.chmod(token_file, 0o600)
        audit_db = os.path.join(work, "audit.db")
        http_port, zport = free_port(), free_port()
        zep = f"tcp/127.0.0.1:{zport}"
        spawn("supervisor", [f"{a.bin}/supervisor", "--http", f"127.0.0.1:{http_port}",
                             "--token-file", token_file, "--key", key, "--bind", "127.0.0.1:0",
                             "--audit", audit_db,
                             "--zenoh-listen", zep, "--zenoh-no-multicast"])
        base = f"http://127.0.0.1:{http_port}"
        wait_for("the supervisor's page", lambda: http("GET", f"{base}/api/fleet")[0] == 200, 60)
        if a.operator:
            wd = operator_checks(a, work, spawn, check, key, token, base, zep)
            raise OperatorDone()
        for i in range(1, n + 1):
            cfg = os.path.join(work, f"gw{i}.toml")
            with open(cfg, "w") as f:
                # Each pair on its own strip of the field: origins 40 m apart, east.
                f.write(f'[link]\nmaster_ids = ["master{i}"]\nslave_id = "slave{i}"\n'
                        f'supervisor_ids = ["supervisor1"]\n\n[origin]\n'
                        # Default plausibility: the envelope follows each feedback's receive
                        # time (issue #25 item 3), so a late embedded tractor is judged by
                        # what it could have shown then.
                        f'lat_deg = 43.0731\nlon_deg = {141.3375 + 0.00049 * (i - 1):.6f}\n')
            port = free_port()
            spawn(f"gateway{i}", [f"{a.bin}/gateway", "--key", key, "--config", cfg,
                                  "--listen", f"127.0.0.1:{port}", "--telemetry",
                                  "--zenoh-connect", zep, "--zenoh-no-multicast"])
            # The last pair (of two or more) runs GOTO, so that a path is drawn too.
            scenario = "goto-slowdown" if n >= 2 and i == n else "follow"
            spawn(f"master{i}", [f"{a.bin}/master-sim", scenario, "--key", key, "--config", cfg,
                                 "--target", f"127.0.0.1:{port}", "--sender-id", f"master{i}",
                                 "--slave-id", f"slave{i}", "--duration", "600", "--telemetry",
                                 "--zenoh-connect", zep, "--zenoh-no-multicast"])
        ud = os.path.join(work, "chromium-profile")
        os.mkdir(ud)
        dport = free_port()
        spawn("chromedriver", [shutil.which("chromedriver") or "/usr/bin/chromedriver",
                               f"--port={dport}"])
        wd = WebDriver(f"http://127.0.0.1:{dport}")
        wait_for("chromedriver", lambda: http("GET", f"{wd.url}/status")[0] == 200, 30)
        wd.start(ud)
        wd.get(base + "/")

        # 1. One marker per vehicle, and they move.
        keys = {f"fleet1/{r}{i}" for i in range(1, n + 1) for r in ("master", "slave")}
        markers_js = "return window.view ? window.view.markers : {}"
        m1 = wait_for(f"{2 * n} markers", lambda: (lambda m: m if set(m) == keys else None)(
            wd.js(markers_js)), 90)
        check(set(m1) == keys, f"one marker per vehicle: {sorted(m1)}")
        cards = wd.js("return document.querySelectorAll('.card').length")
        check(cards == 2 * n, f"one card per vehicle ({cards})")
        if a.bench > 0:
            bench(wd, procs, a.bench, n)
            return 0
        # Every slave engaged in FOLLOW before the rest of the test.
        wait_for("every slave engaged", lambda: all(
            v["gate"] == "engaged" for k, v in wd.js(markers_js).items() if v["role"] == "slave"), 60)
        # Every marker moves on the page: each one leaves its first position by > 0.3 m (the
        # slaves start at their slot and move as their master speeds up; up to 30 s).
        m1 = wd.js(markers_js)
        moved = set()

        def all_moved():
            m2 = wd.js(markers_js)
            for k in keys:
                if k in m2 and abs(m2[k]["x"] - m1[k]["x"]) + abs(m2[k]["y"] - m1[k]["y"]) > 0.3:
                    moved.add(k)
            return moved == keys

        try:
            wait_for("every marker to move", all_moved, 30)
        except AssertionError:
            pass
        check(moved == keys, f"every marker moved: {sorted(moved)} of {sorted(keys)}")
        # Each FOLLOW slave's target point is drawn, a few metres from it (the slaves hold
        # their slot within a metre or two; the target sits d behind / beside the master).
        m3 = wd.js(markers_js)
        gaps = {k: (None if v.get("target") is None else
                    round(math.hypot(v["target"][0] - v["x"], v["target"][1] - v["y"]), 2))
                for k, v in m3.items() if v["role"] == "slave" and v["mode"] == "follow"}
        check(len(gaps) == (n - 1 if n >= 2 else n) and
              all(g is not None and g < 10.0 for g in gaps.values()),
              f"every FOLLOW slave's target drawn near it (m): {gaps}")
        if n >= 2:
            # The GOTO slave's path left to drive is drawn: several points, ending at its goal,
            # which lies ahead of it (goto-slowdown's target is tens of metres away).
            g = m3.get(f"fleet1/slave{n}", {})
            end, tgt = g.get("path_end"), g.get("target")
            ok = (g.get("mode") == "goto" and g.get("path_points", 0) >= 2 and end is not None
                  and tgt is not None and math.hypot(end[0] - tgt[0], end[1] - tgt[1]) < 1.0
                  and math.hypot(tgt[0] - g["x"], tgt[1] - g["y"]) > 5.0)
            check(ok, f"the GOTO slave's path drawn to its goal: mode {g.get('mode')}, "
                      f"{g.get('path_points')} points, end {end}, goal {tgt}")

        # 2. A chosen signal's chart updates.
        wd.js("""const v = document.getElementById('chart-vehicle'); v.value = 'fleet1/slave1';
                 v.dispatchEvent(new Event('change'));""")
        sig = "EEC1.EngSpeed"
        wait_for("the signal list", lambda: wd.js(
            f"return [...document.getElementById('chart-signal').options].some(o => o.value == '{sig}')"), 30)
        wd.js(f"document.getElementById('chart-signal').value = '{sig}'")
        c1 = wait_for("chart points", lambda: (lambda c: c if c["drawn"] > 2 and c["signal"] == sig else None)(
            wd.js("return window.view.chart")), 30)
        time.sleep(1.5)
        c2 = wd.js("return window.view.chart")
        check(c2["signal"] == sig and c2["lastT"] > c1["lastT"],
              f"chart of {sig} updates: last point {c1['lastT']:.2f} -> {c2['lastT']:.2f}, {c2['drawn']} points")

        # 3. Without the token nothing can be stopped.
        wd.click("#stop-all")
        wait_for("the refusal", lambda: "REFUSED" in wd.text("#stop-status"), 10)
        wd.click(".card[data-key='fleet1/slave1'] button.stop")
        wait_for("the second refusal", lambda: wd.js(
            "return window.view.lastStop && window.view.lastStop.target == 'fleet1/slave1' && window.view.lastStop.refused"), 10)
        st, _ = http("POST", f"{base}/api/stop", {"target": "all"})
        check(st == 401, f"POST /api/stop without a token: {st}")
        time.sleep(1.2)
        gates = {k: v["gate"] for k, v in wd.js(markers_js).items() if v["role"] == "slave"}
        check(all(g == "engaged" for g in gates.values()), f"still engaged after refused STOPs: {gates}")
        # 4. A wrong token is refused at login.
        wd.type("#token", "not-the-token-at-all")
        wd.click("#login")
        wait_for("wrong-token message", lambda: "wrong token" in wd.text("#auth-status"), 10)
        wd.click("#stop-all")
        wait_for("refusal after a wrong token", lambda: "REFUSED" in wd.text("#stop-status"), 10)

        # 5. With the token: STOP ALL -> every gateway in the safe state within 1 s.
        wd.type("#token", token)
        wd.click("#login")
        wait_for("login", lambda: "logged in" in wd.text("#auth-status"), 10)
        if a.screenshot:
            wd.screenshot(a.screenshot)
        t_click = time.time()
        wd.click("#stop-all")
        t_clicked = time.time()
        last = wait_for("STOP results", lambda: wd.js(
            "return window.view.lastStop && !window.view.lastStop.refused && window.view.lastStop.results"), 10)
        check(len(last) == n and all(o["confirmed"] for o in last),
              "page: every STOP confirmed: " + ", ".join(
                  f"{o['key']} {o['latency_ms'] and round(o['latency_ms'])} ms" for o in last))
        time.sleep(1.0)
        for i in range(1, n + 1):
            text = open(os.path.join(work, f"gateway{i}.log")).read()
            m = re.findall(r"disengaged: stop command[^\n]*? t=([0-9.]+)", text)
            if not m:
                check(False, f"gateway{i}: no 'disengaged: stop command' in its log")
                continue
            t_safe = float(m[-1])
            # The click happened between t_click and t_clicked (WebDriver round trip).
            dt = t_safe - t_click
            check(0 <= t_safe - t_click and t_safe - t_clicked < 1.0,
                  f"gateway{i}: safe state {dt * 1e3:.0f} ms after the click (< 1000 ms)")
        gates = wait_for("safe state on the page", lambda: (lambda g: g if all(
            x == "disengaged" for x in g.values()) else None)(
            {k: v["gate"] for k, v in wd.js(markers_js).items() if v["role"] == "slave"}), 5)
        check(True, f"page shows every slave disengaged: {gates}")
        if a.screenshot:
            wd.screenshot(a.screenshot.replace(".png", "-stopped.png"))

        # 6. The audit trail: the action, an outcome and a release per slave, in the page too.
        slaves = sorted(k for k, v in wd.js(markers_js).items() if v["role"] == "slave")
        def trail_complete():
            st, rows = http("GET", f"{base}/api/audit")
            if st != 200:
                return None
            rel = [r for r in rows if r["kind"] == "release"]
            return rows if len(rel) >= n else None
        rows = wait_for("the releases in the audit trail", trail_complete, 10)
        actions = [r for r in rows if r["kind"] == "action"]
        check(len(actions) == 1 and actions[0]["what"] == "STOP ALL" and actions[0]["vehicle"] == "all"
              and actions[0]["who"].startswith("token:") and token not in actions[0]["who"],
              f"audit: one STOP ALL action by the token's identity (the refused ones are not actions): {actions}")
        outs = [r for r in rows if r["kind"] == "outcome"]
        check(sorted(r["vehicle"] for r in outs) == slaves
              and all(r["ref_id"] == actions[0]["id"] and r["outcome"].startswith("confirmed in") for r in outs),
              f"audit: a confirmed outcome per slave, naming the action: {outs}")
        rels = [r for r in rows if r["kind"] == "release"]
        check(sorted(r["vehicle"] for r in rels) == slaves and all("stop command" in r["outcome"] for r in rels),
              f"audit: a release per slave with its reason: {rels}")
        ids = [r["id"] for r in rows]
        audit_ids = ids
        check(ids == sorted(ids) and actions[0]["id"] < min(r["id"] for r in outs),
              f"audit: rows in the order written, the action before its outcomes: {ids}")
        shown = wait_for("the page's history", lambda: (lambda h: h if h and h.get("kept") and len(h["rows"]) >= len(rows) else None)(
            wd.js("return window.view.history")), 10)
        check([r["id"] for r in shown["rows"]][:len(rows)] == ids, "page: the history lists every row in order")
        wd.js(f"document.getElementById('history-vehicle').value = '{slaves[0]}'; refreshHistory();")
        one = wait_for("the history filtered", lambda: (lambda h: h if h and h["rows"] and all(
            r["vehicle"] in (slaves[0], "all") for r in h["rows"]) else None)(wd.js("return window.view.history")), 10)
        check(len(one["rows"]) == 3, f"page: {slaves[0]}'s history: the action, its outcome, its release: {len(one['rows'])} rows")

        # Stale after 1 s: stop one master-sim's publishing by killing it.
        name, p = next((nm, pp) for nm, pp in procs if nm == "master1")
        p.send_signal(signal.SIGTERM)
        st = wait_for("master1 drawn stale", lambda: wd.js(
            "return window.view.markers['fleet1/master1'].stale"), 10)
        check(bool(st), "a vehicle not heard from for 1 s is drawn stale")
    except OperatorDone:
        pass
    except Exception as e:  # noqa: BLE001 - any failure fails the test, with its reason
        check(False, f"{type(e).__name__}: {e}")
    finally:
        if wd:
            wd.quit()
        for name, p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        # The trail outlives the supervisor: exported after it stopped, the same rows in order.
        if audit_ids:
            ex = subprocess.run([f"{a.bin}/supervisor", "--audit", audit_db, "--export", "csv"],
                                capture_output=True, text=True, timeout=30)
            lines = ex.stdout.splitlines()
            got = [int(l.split(",", 1)[0]) for l in lines[1:]]
            check(ex.returncode == 0 and lines[:1] == ["id,t_unix,kind,who,what,vehicle,outcome,ref_id"]
                  and got[:len(audit_ids)] == audit_ids and got == sorted(got),
                  f"--export csv after the supervisor stopped: {len(got)} rows, the {len(audit_ids)} seen first, in order ({ex.stderr.strip()})")
        if fails or a.keep:
            print(f"logs in {work}")
            for name, _ in procs:
                if fails:
                    print(f"--- {name} (last lines)")
                    print("".join(open(os.path.join(work, f"{name}.log")).readlines()[-15:]))
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"supervisor browser test: {'FAILED: ' + '; '.join(fails) if fails else 'all checks passed'}")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
