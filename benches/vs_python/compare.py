#!/usr/bin/env python3
"""workcell against the pipeline a user would write in Python, and against the bare AprilTag C
detector, side by side in one run (issue 16). Run it with `make bench-python` (a venv with the pinned
packages of requirements.txt; loopback only, bounded: ROUNDS × PER_ROUND requests per measure).

Scenes (rendered by `workcell render`, 1280×720, the demo camera):
  dark       the demo scene: dark table, bright parts, one 20 mm tag on a part (the demo cell)
  light      light textured table, dark parts, four 40 mm tag36h11 tags on white paper
  cluttered  light table, twelve dark parts, four tags, stronger texture
For `light` and `cluttered` the cell is the demo cell with the detector at the issue's settings:
decimate 2, 1 thread, refine edges, the library's default quad contrast (min_white_black_diff 5),
dark parts (invert); the bare detector searches the whole image, the pick where the cell's
`tags.search = "auto"` says (two passes where the geometry guarantees every tag is found).

Measures, in alternating rounds:
  pick      POST /v1/pick over HTTP/1.1 keep-alive, at 1 and at 2 workers (separate servers)
  bare      the AprilTag C detector on the decoded image (pupil-apriltags, the same C library through
            a thin ctypes binding; detection only, same settings)
  python    OpenCV-Python decode + Otsu + contours + moments/Hu, pupil-apriltags detect with pose,
            Robotics Toolbox analytic IK (Puma 560, all eight configurations) for the first tag
"""
import json, os, re, statistics, subprocess, sys, tempfile, time, http.client

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(REPO, "target", "release", "workcell")
ROUNDS = int(os.environ.get("ROUNDS", "7"))
PER_ROUND = int(os.environ.get("PER_ROUND", "15"))

import numpy as np
import cv2
import pupil_apriltags
import roboticstoolbox as rtb
from spatialmath import SE3

cv2.setNumThreads(1)


def cell_text(light):
    t = open(os.path.join(REPO, "calibration", "cells", "demo.toml")).read()
    t = t.replace('"../', '"' + os.path.join(REPO, "calibration") + "/")
    if light:
        t = re.sub(r"^invert = .*$", "invert = true", t, flags=re.M)
        t = re.sub(r"^decimate = .*$", "decimate = 2.0", t, flags=re.M)
        t = re.sub(r"^min_white_black_diff = .*$", "min_white_black_diff = 5", t, flags=re.M)
        # The cell's own search (`auto`): the bare detector searches the whole image, the pick
        # as the cell's geometry allows. The scene's tags are 40 mm: say so (and no 30 mm bundle).
        t = re.sub(r"^search = .*$", 'search = "auto"', t, flags=re.M)
        t = re.sub(r"^default_size_m = .*$", "default_size_m = 0.04", t, flags=re.M)
        t = re.sub(r"^sizes = .*$", "sizes = {}", t, flags=re.M)
        t = re.sub(r"\[\[tags\.bundles\]\].*?\n\]\n", "", t, flags=re.S)
    return t


def scene_text(cell, light, clutter):
    look = (
        "plane_grey = 60.0\ngradient = 20.0\ntexture = 4.0\n"
        if not light
        else "plane_grey = 185.0\ngradient = 15.0\ntexture = %.1f\npart_contrast = -120.0\n" % (14.0 if clutter else 8.0)
    )
    s = 'cell = "%s"\n[look]\n%snoise_sigma = 2.0\nblur_sigma_px = 0.7\njpeg_quality = 0\nsupersample = 2\n' % (cell, look)
    parts = [("bracket", -0.06, 0.03, 25.0), ("washer", 0.05, 0.035, 0.0), ("plate", -0.04, -0.04, -40.0)]
    if clutter:
        parts += [("wedge", 0.0, 0.0, 60.0), ("slotted_bar", 0.09, -0.045, 15.0), ("washer", -0.1, 0.0, 0.0),
                  ("bracket", 0.1, 0.06, -30.0), ("wedge", -0.1, 0.065, 100.0), ("washer", 0.02, -0.07, 0.0),
                  ("plate", 0.04, 0.075, 5.0), ("washer", -0.13, -0.06, 0.0), ("wedge", 0.125, 0.0, -70.0)]
    for p, x, y, th in parts:
        s += '[[objects]]\npart = "%s"\nx_m = %f\ny_m = %f\ntheta_deg = %f\n' % (p, x, y, th)
    if light:
        for i, (x, y) in enumerate([(-0.13, 0.075), (0.13, 0.075), (-0.13, -0.085), (0.13, -0.085)]):
            s += "[[tags]]\nid = %d\nx_m = %f\ny_m = %f\ntheta_deg = %f\nsize_m = 0.04\nheight_m = 0.0\n" % (i, x, y, 10.0 * i)
    else:
        s += "[[tags]]\nid = 5\nx_m = -0.04\ny_m = -0.04\ntheta_deg = -40.0\nsize_m = 0.02\nheight_m = 0.004\n"
    return s


class Server:
    def __init__(self, cell, workers, port):
        self.port = port
        self.p = subprocess.Popen([BIN, "serve", "--cell", cell, "--bind", "127.0.0.1:%d" % port,
                                   "--workers", str(workers)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(200):
            try:
                c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
                c.request("GET", "/healthz")
                if c.getresponse().status == 200:
                    break
            except OSError:
                time.sleep(0.05)
        if self.p.poll() is not None:
            # Another server (a run left behind) answers on this port: it would be measured instead.
            raise RuntimeError("workcell serve on port %d exited at once (port in use?)" % port)
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)

    def pick(self, png):
        # The server closes a keep-alive connection idle for its header timeout (10 s) while the
        # other measures run: reconnect once (each timed batch starts with an untimed pick).
        for attempt in (0, 1):
            try:
                self.conn.request("POST", "/v1/pick", body=png, headers={"Content-Type": "image/png"})
                r = self.conn.getresponse()
                body = r.read()
                return r.status, json.loads(body)
            except (ConnectionError, http.client.HTTPException):
                if attempt:
                    raise
                self.conn.close()
                self.conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)

    def close(self):
        self.p.terminate()
        self.p.wait()


def detector(light):
    return pupil_apriltags.Detector(families="tag36h11", nthreads=1, quad_decimate=2.0 if light else 1.0,
                                    quad_sigma=0.0, refine_edges=1, decode_sharpening=0.25)


PUMA = rtb.models.DH.Puma560()
K = np.array([[1100.0, 0, 640.0], [0, 1100.0, 360.0], [0, 0, 1]])


def python_pipeline(png, det, light):
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    flag = cv2.THRESH_BINARY_INV if light else cv2.THRESH_BINARY
    _, mask = cv2.threshold(img, 0, 255, flag | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    feats = []
    for c in contours:
        if cv2.contourArea(c) < 300:
            continue
        m = cv2.moments(c)
        feats.append((m["m10"] / m["m00"], m["m01"] / m["m00"], cv2.HuMoments(m).ravel()))
    tags = det.detect(img, estimate_tag_pose=True, camera_params=(K[0, 0], K[1, 1], K[0, 2], K[1, 2]),
                      tag_size=0.04 if light else 0.02)
    sols = []
    if tags:
        t = tags[0]
        T = SE3.Rt(t.pose_R, t.pose_t.ravel())
        # A reachable hand pose near the tag (the camera frame is not the Puma's base): the IK call's
        # cost is what matters here.
        goal = SE3(0.4, 0.1, 0.2) * SE3.Rx(np.pi) * SE3.Rz(float(np.arctan2(T.R[1, 0], T.R[0, 0])))
        for conf in ["lun", "luf", "ldn", "ldf", "run", "ruf", "rdn", "rdf"]:
            sols.append(PUMA.ikine_a(goal, config=conf))
    return len(feats), len(tags), len(sols)


def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(round(q * (len(v) - 1))))]


def main():
    out = tempfile.mkdtemp(prefix="workcell_vs_python_")
    cells = {}
    for light in (False, True):
        path = os.path.join(REPO, "calibration", "cells", "demo.toml") if not light else os.path.join(out, "cell_light.toml")
        if light:
            open(path, "w").write(cell_text(True))
        cells[light] = path
    scenes = {}
    for name, light, clutter in [("dark", False, False), ("light", True, False), ("cluttered", True, True)]:
        st = os.path.join(out, name + ".toml")
        open(st, "w").write(scene_text(cells[light], light, clutter))
        d = os.path.join(out, name)
        subprocess.run([BIN, "render", "--scene", st, "--out", d], check=True, stdout=subprocess.DEVNULL)
        png = open(os.path.join(d, [f for f in os.listdir(d) if f.endswith(".png")][0]), "rb").read()
        scenes[name] = (png, light)
    port = 18480
    servers = {}
    for light in (False, True):
        for w in (1, 2):
            servers[(light, w)] = Server(cells[light], w, port)
            port += 1
    dets = {False: detector(False), True: detector(True)}
    t = {(s, m): [] for s in scenes for m in ("pick_1", "pick_2", "bare", "python")}
    statuses = {}
    # Warm-up, and what each answers.
    for s, (png, light) in scenes.items():
        for w in (1, 2):
            code, v = servers[(light, w)].pick(png)
            statuses[s] = (v.get("status") or v.get("error", {}).get("code"), v.get("timings_ms") or v.get("error", {}).get("details", {}).get("timings_ms"))
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
        statuses[s] += (len(dets[light].detect(img)), python_pipeline(png, dets[light], light))
    for r in range(ROUNDS):
        for s, (png, light) in scenes.items():
            img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
            order = ["pick_1", "pick_2", "bare", "python"]
            if r % 2:
                order.reverse()
            for m in order:
                if m.startswith("pick"):
                    servers[(light, int(m[-1]))].pick(png)
                for _ in range(PER_ROUND):
                    t0 = time.perf_counter()
                    if m.startswith("pick"):
                        servers[(light, int(m[-1]))].pick(png)
                    elif m == "bare":
                        dets[light].detect(img)
                    else:
                        python_pipeline(png, dets[light], light)
                    t[(s, m)].append((time.perf_counter() - t0) * 1e3)
    for sv in servers.values():
        sv.close()
    report = {}
    print("scene       pick 1 worker p50/p99   pick 2 workers p50/p99   bare C p50   python p50   pick/bare   python/pick")
    for s in scenes:
        p1, p2, b, py = (t[(s, m)] for m in ("pick_1", "pick_2", "bare", "python"))
        row = {
            "pick_1_p50_ms": pct(p1, 0.5), "pick_1_p99_ms": pct(p1, 0.99),
            "pick_2_p50_ms": pct(p2, 0.5), "pick_2_p99_ms": pct(p2, 0.99),
            "bare_p50_ms": pct(b, 0.5), "python_p50_ms": pct(py, 0.5),
            "status": statuses[s][0], "timings_ms": statuses[s][1], "bare_tags": statuses[s][2],
            "python_found": statuses[s][3],
        }
        best = min(row["pick_1_p50_ms"], row["pick_2_p50_ms"])
        row["pick_over_bare"] = best / row["bare_p50_ms"]
        row["python_over_pick"] = row["python_p50_ms"] / best
        report[s] = row
        print("%-10s  %6.2f / %6.2f ms        %6.2f / %6.2f ms         %6.2f ms    %6.2f ms    %5.2f×      %5.2f×" % (
            s, row["pick_1_p50_ms"], row["pick_1_p99_ms"], row["pick_2_p50_ms"], row["pick_2_p99_ms"],
            row["bare_p50_ms"], row["python_p50_ms"], row["pick_over_bare"], row["python_over_pick"]))
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
