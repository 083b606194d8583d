#!/usr/bin/env python3
"""Records the service's answers over its real protocols, for comparing two builds (issue 34: "the
recorded answers are identical"): for each frame, the flat answer of `POST /v1/plc/pick` and the
Modbus result block after a trigger on the same frame, then the batch JSONL of images/regression.
Timing fields (`ms`, `frame_age_ms`, the frame-age register, batch `timings_ms`) are masked.

    scripts/record-answers.py target/debug/workcell OUT_DIR
"""
import json, os, re, shutil, socket, struct, subprocess, sys, tempfile, time, urllib.request

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FRAMES = ["images/demo/scene_1_0000.png"] + [
    f"images/regression/{n}" for n in sorted(os.listdir(os.path.join(ROOT, "images/regression")))
    if n.endswith(".jpg")][:12]
TARGETS = [None, "bracket", "tag:77"]


def free_port():
    s = socket.socket(); s.bind(("127.0.0.1", 0)); p = s.getsockname()[1]; s.close(); return p


def http(port, method, path, body=b"", ctype="application/json"):
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", data=body if method != "GET" else None,
                                 method=method, headers={"Content-Type": ctype})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def mb(sock, tid, pdu, unit=1):
    sock.sendall(struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu)
    head = b""
    while len(head) < 7:
        head += sock.recv(7 - len(head))
    n = struct.unpack(">H", head[4:6])[0] - 1
    body = b""
    while len(body) < n:
        body += sock.recv(n - len(body))
    return body


def read_regs(sock, addr, n):
    b = mb(sock, 1, struct.pack(">BHH", 3, addr, n))
    assert b[0] == 3, b
    return list(struct.unpack(f">{n}H", b[2:2 + 2 * n]))


def write_regs(sock, addr, words):
    b = mb(sock, 2, struct.pack(">BHHB", 16, addr, len(words), 2 * len(words)) + struct.pack(f">{len(words)}H", *words))
    assert b[0] == 16, b


def masked_flat(text):
    return re.sub(rb'"(ms|fa|frame_age_ms)":\s*\d+', rb'"\1":0', text).decode()


def main():
    exe, out = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    os.makedirs(out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="record-answers-")
    shutil.copytree(os.path.join(ROOT, "calibration"), os.path.join(work, "calibration"))
    cell = os.path.join(work, "calibration/cells/demo.toml")
    text = open(cell).read()
    text = text.replace('path = "../../images/demo"', f'path = "{ROOT}/images/demo"')
    hp, mp = free_port(), free_port()
    text += f'\n[modbus]\nbind = "127.0.0.1:{mp}"\ncamera = "station"\n'
    open(cell, "w").write(text)
    proc = subprocess.Popen([exe, "serve", "--cell", cell, "--bind", f"127.0.0.1:{hp}", "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    lines = []
    try:
        for _ in range(200):
            try:
                if http(hp, "GET", "/healthz")[0] == 200:
                    break
            except OSError:
                time.sleep(0.1)
        sock = socket.create_connection(("127.0.0.1", mp))
        seq = 0
        for f in FRAMES:
            img = open(os.path.join(ROOT, f), "rb").read()
            ct = "image/png" if f.endswith(".png") else "image/jpeg"
            assert http(hp, "PUT", "/v1/cameras/station/frame", img, ct)[0] == 200
            for t in TARGETS:
                seq += 1
                body = {"seq": seq, "camera": "station"}
                if t:
                    body["target"] = t
                st, ans = http(hp, "POST", "/v1/plc/pick", json.dumps(body).encode())
                lines.append(f"plc {f} {t} {st} {masked_flat(ans)}")
                # Modbus: the same frame, target 0 (best) or the tag ID / part index.
                code = 0 if t is None else (1 if t == "bracket" else 1077)
                write_regs(sock, 1, [seq, code, 0])
                write_regs(sock, 0, [1])
                for _ in range(500):
                    hs = read_regs(sock, 20, 4)
                    if hs[0] == seq and hs[1] & 4:
                        break
                    time.sleep(0.01)
                res = read_regs(sock, 30, 38)
                res[36] = 0  # frame age (ms)
                lines.append(f"modbus {f} {t} {hs[2]} {res}")
    finally:
        proc.terminate()
        proc.wait()
    open(os.path.join(out, "plc_modbus.txt"), "w").write("\n".join(lines) + "\n")
    # The batch JSONL of images/regression, timings masked.
    r = subprocess.run([exe, "batch", os.path.join(ROOT, "images/regression"), "--no-timings", "--out",
                        os.path.join(out, "batch.jsonl")], cwd=ROOT, capture_output=True, text=True)
    rows = open(os.path.join(out, "batch.jsonl")).read().splitlines()
    open(os.path.join(out, "batch_stdout.txt"), "w").write(re.sub(r"\d+(\.\d+)? ?ms", "N ms", r.stdout))
    print(f"{len(lines)} PLC/Modbus answers, {len(rows)} batch rows -> {out} (batch exit {r.returncode})")
    shutil.rmtree(work)


main()
