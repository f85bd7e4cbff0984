"""Re-run the attacks of issue 11 against the `smatui` command and print what each one did.

Each line: the attack, the exit status, the wall time and the last line on stderr (or the outcome).
Needs root for the 1 MB tmpfs (full disk) and the read-only mount; those are skipped otherwise.
Run: python3 benchmarks/issue11_attacks.py [--keep DIR]
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMATUI = [sys.executable, "-m", "smatui.cli"]
RUN = ["run", "--controller", "C2", "--t-set", "140", "--cycles", "2", "--bundle", "B01"]


def smatui(*args, timeout=300, **kw):
    t0 = time.perf_counter()
    try:
        r = subprocess.run([*SMATUI, *map(str, args)], capture_output=True, text=True, timeout=timeout, **kw)
        return r.returncode, time.perf_counter() - t0, r.stdout, r.stderr
    except subprocess.TimeoutExpired:
        return "TIMEOUT", time.perf_counter() - t0, "", ""


def show(name, rc, secs, out, err, note=""):
    last = (err.strip().splitlines() or [""])[-1]
    tb = " TRACEBACK" if "Traceback" in err else ""
    lines = len(err.strip().splitlines())
    print(f"{name:<38} exit {rc!s:>3} {secs:6.2f} s  stderr {lines} line(s){tb}: {last[:150]}{note}")


def mount(dir_, opts):
    dir_.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(dir_)], capture_output=True).returncode == 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--keep", help="work in this folder and keep it")
    args = ap.parse_args()
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="issue11-"))
    tmp.mkdir(parents=True, exist_ok=True)

    print("== 1. full disk")
    tiny = tmp / "tiny"
    if mount(tiny, "size=1m"):
        show(
            "100-cycle run into a 1 MB tmpfs",
            *smatui(*RUN[:-4], "--cycles", "100", "--bundle", "B1", "--sessions", tiny / "s"),
        )
        # The free-space check refuses it before it starts; to fill the disk during a run, start small runs
        # into a disk with 40 kB left until one hits the end of it.
        (tiny / "s").mkdir(exist_ok=True)
        free = shutil.disk_usage(tiny).free
        (tiny / "filler").write_bytes(b"\0" * max(0, free - 600_000))

        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        code = (
            "import smatui.store.folder as f; f.SESSION_MARGIN_BYTES = 0; f.ROW_SAFETY = 0.01; "
            "import sys; from smatui.cli import main; sys.exit(main(sys.argv[1:]))"
        )
        t0 = time.perf_counter()
        r = subprocess.run(
            [
                sys.executable,
                "-c",
                code,
                *RUN[:-4],
                "--cycles",
                "100",
                "--bundle",
                "B2",
                "--sessions",
                str(tiny / "s"),
                "--session",
                "full",
                "--json",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        show("disk fills during the run", r.returncode, time.perf_counter() - t0, r.stdout, r.stderr)
        from smatui.store.session import read_session

        if (tiny / "s" / "full.h5").exists():
            s = read_session(tiny / "s" / "full.h5")
            kinds = [e["kind"] for e in s.events]
            print(
                f"   file: status {s.status!r}, {len(s.samples)} rows, zero rows from {s.zero_rows_from}, "
                f"events {kinds[-4:]}; JSON status {json.loads(r.stdout)['status'] if r.stdout else None}"
            )
        subprocess.run(["umount", "-l", str(tiny)])
    else:
        print("   (cannot mount a tmpfs: not root)")

    print("== 2. truncated file in a folder")
    good = tmp / "good"
    for t in (120, 160, 200):
        smatui(*RUN[:4], str(t), "--cycles", "12", "--bundle", f"G{t}", "--sessions", good, "--session", f"g{t}")
    cut = tmp / "cut"
    shutil.copytree(good, cut)
    data = (good / "g160.h5").read_bytes()
    (cut / "cut_200k.h5").write_bytes(data[:200_000])
    (cut / "cut_100.h5").write_bytes(data[:100])
    show("report of a folder with 2 truncated files", *smatui("report", cut, timeout=120))

    print("== 3. bad files in a report")
    import h5py
    import numpy as np

    bad = tmp / "bad"
    shutil.copytree(good, bad)
    for name, key, value in (("abc", "format_version", "abc"), ("notset", "t_set_c", None), ("ch9", "channel", "9")):
        shutil.copy(good / "g160.h5", bad / f"{name}.h5")
        with h5py.File(bad / f"{name}.h5", "a") as f:
            if value is None:
                del f.attrs[key]
            else:
                f.attrs[key] = value
    with h5py.File(bad / "mark_only.h5", "w", libver="latest") as f:
        f.attrs["format"] = "smatui-session"
    shutil.copy(good / "g160.h5", bad / "died.h5")
    with h5py.File(bad / "died.h5", "a") as f:
        f["status"][()] = np.array(b"running".ljust(16), dtype="S16")
    rc, secs, out, err = smatui("report", bad, "--json")
    doc = json.loads(out) if out else {}
    show(
        "report: abc, no t_set, ch 9, mark only",
        rc,
        secs,
        out,
        err,
        f" | {len(doc.get('trials', []))} trials, skipped {len(doc.get('skipped', []))}, flagged "
        f"{[Path(f['path']).name for f in doc.get('flagged', [])]}",
    )
    for line in err.strip().splitlines():
        print("   " + line[:160])

    print("== 4. values that switch protection off")
    for name, extra in (
        ("--hard-limit nan", ["--hard-limit", "nan"]),
        ("--hard-limit 1000", ["--hard-limit", "1000"]),
        ("--hard-limit inf", ["--hard-limit", "inf"]),
    ):
        show(name, *smatui(*RUN, *extra, "--sessions", tmp / "p4"))
    show("calibrate --temp-limit nan", *smatui("calibrate", "--temp-limit", "nan", "--sessions", tmp / "p4"))
    show("calibrate --minutes inf", *smatui("calibrate", "--minutes", "inf", "--sessions", tmp / "p4"))
    for v in ("-300", "nan", "inf"):
        show(
            f"import --t-set {v}",
            *smatui(
                "import",
                "timeseries",
                "x.csv",
                "--controller",
                "C1",
                "--t-set",
                v,
                "--bundle",
                "B1",
                "--sessions",
                tmp / "p4",
            ),
        )
    csv = tmp / "per.csv"
    csv.write_text("controller,t_set_c,cycle,f_max_n\nC9,140,1,1.5\n")
    show("report --csv controller C9", *smatui("report", "--csv", csv))
    csv.write_text("controller,t_set_c,cycle,f_max_n\nC1,-500,1,1.5\n")
    show("report --csv T_SET -500", *smatui("report", "--csv", csv))

    print("== 5. eight concurrent runs into one folder")
    shared = tmp / "shared"
    procs = [
        subprocess.Popen(
            [*SMATUI, *RUN[:-2], "--bundle", f"C{i}", "--sessions", str(shared)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(8)
    ]
    rcs = [p.wait() for p in procs]
    reg = json.loads((shared / "bundles.json").read_text())["bundles"]
    mode = oct(os.stat(shared / "bundles.json").st_mode & 0o777)
    temps = [p.name for p in shared.glob(".bundles-*")]
    print(f"   exits {rcs}; bundles in bundles.json: {len(reg)} of 8; mode {mode}; temp files left {temps}")
    p1 = subprocess.Popen(
        [*SMATUI, *RUN[:-4], "--cycles", "30", "--bundle", "SAME", "--sessions", str(shared), "--speed", "5"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4)
    show("second run on a bundle in use", *smatui(*RUN[:-2], "--bundle", "SAME", "--sessions", shared))
    p1.send_signal(signal.SIGKILL)
    p1.wait()
    (shared / "bundles.json").write_text("{corrupt")
    show("run with a corrupt bundles.json", *smatui(*RUN, "--sessions", shared))
    show("sessions reindex", *smatui("sessions", "reindex", "--sessions", shared))
    reg = json.loads((shared / "bundles.json").read_text())["bundles"]
    print(f"   after reindex: {len(reg)} bundles, SAME sessions {reg.get('SAME', {}).get('sessions')}")

    print("== 6. tracebacks")
    (tmp / "afile").write_text("x")
    show("--sessions is a file", *smatui(*RUN, "--sessions", tmp / "afile"))
    ro = tmp / "ro"
    if mount(ro, "ro,size=1m"):
        show("--sessions on a read-only fs", *smatui(*RUN, "--sessions", ro / "s"))
        subprocess.run(["umount", "-l", str(ro)])
    show(
        "calibrate --channel 9",
        *smatui("calibrate", "--minutes", "1", "--channel", "9", "--sessions", tmp / "p6"),
        note=f" | files left: {len(list((tmp / 'p6').glob('*.h5')))}",
    )
    show(
        "--save-model into a missing folder",
        *smatui("calibrate", "--minutes", "1", "--save-model", tmp / "nope" / "m.json", "--sessions", tmp / "p6"),
    )
    (tmp / "list.json").write_text("[1, 2]")
    show("--model is a JSON list", *smatui(*RUN, "--model", tmp / "list.json", "--sessions", tmp / "p6"))
    (tmp / "null.json").write_text('{"a1": 0.98, "a2": 5, "a3": 0.7, "dt_s": null}')
    show("--model with dt_s null", *smatui(*RUN, "--model", tmp / "null.json", "--sessions", tmp / "p6"))
    two = [
        subprocess.Popen(
            [*SMATUI, *RUN, "--bundle", f"T{i}", "--sessions", str(tmp / "p6"), "--session", "same"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [(p.wait(), p.stderr.read().strip()) for p in two]
    print(
        f"   two runs, one --session name: exits {[o[0] for o in outs]}; loser says: "
        f"{[o[1][:110] for o in outs if o[0]][:1]}"
    )
    csv.write_text("controller,t_set_c,cycle,f_max_n\nC1,140,1e20,1.5\n")
    show("CSV cycle 1e20", *smatui("report", "--csv", csv))
    show("--speed 1e-300", *smatui(*RUN, "--speed", "1e-300", "--sessions", tmp / "p6"))
    show(
        "camera-calib --board 99999x99999",
        *smatui("camera-calib", "x.png", "--board", "99999x99999", "--square-mm", "20", "--out", tmp / "c.json"),
    )
    for delay in (0.3, 0.6, 1.2):
        p = subprocess.Popen(
            [*SMATUI, *RUN, "--sessions", str(tmp / f"sig{delay}"), "--speed", "20"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate()
        show(f"SIGINT after {delay} s", p.returncode, delay, out, err, f" | stdout: {out.strip()[:60]}")

    print("== 7. native code")
    import cv2

    video = tmp / "black.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for _ in range(5):
        w.write(np.zeros((240, 320, 3), np.uint8))
    w.release()
    for q in ("400", "nan"):
        show(f"track --quad-decimate {q}", *smatui("track", video, "--tag-size-mm", "25", "--quad-decimate", q))

    print("== 8. names and limits")
    show("bundle 's1\\n'", *smatui(*RUN[:-2], "--bundle", "s1\n", "--sessions", tmp / "p8"))
    rc, secs, out, err = smatui(*RUN[:-2], "--bundle", "B" + "x" * 40, "--sessions", tmp / "p8", "--json")
    show(
        "bundle id of 41 characters",
        rc,
        secs,
        out,
        err,
        f" | session {Path(json.loads(out)['session']).name}" if rc == 0 else "",
    )
    show("demo --jobs 0", *smatui("demo", "--jobs", "0", "--sessions", tmp / "demo0"))
    show(
        "demo --jobs 100000 --cycles 1",
        *smatui("demo", "--jobs", "100000", "--cycles", "1", "--lift-cycles", "0", "--sessions", tmp / "demo1"),
    )
    print(f"(work folder {tmp})")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
