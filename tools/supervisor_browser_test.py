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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release")
    ap.add_argument("--vehicles", type=int, default=3)
    ap.add_argument("--screenshot", default=None, help="also save a screenshot of the page here")
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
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
