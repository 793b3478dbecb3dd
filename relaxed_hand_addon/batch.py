"""Baking many shots: one worker process per shot (``bake``), a few at a time.

A worker is the same command line run as another process, so a shot that crashes Blender
takes only itself down, and shots spread over the cores (Blender evaluates one scene on one
core).  Each shot's output is written atomically by its worker; beside the outputs, in
``<out-dir>/.relaxed_hand/``, a record per shot says what the output was baked from (the
input's size and time, the add-on version, the options) and the worker's log, so a second
run skips the shots whose output is still up to date.  No Blender in this module.
"""

import json
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field

from .version import __version__

RECORDS = ".relaxed_hand"
PACKAGE_PARENT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class BatchError(Exception):
    """Bad input to the whole batch (no shots, two shots with one output...): one sentence."""


@dataclass
class Shot:
    input: str
    output: str
    status: str = "pending"  # baked | skipped | failed
    reason: str = ""
    seconds: float = 0.0
    report: dict = field(default_factory=dict)

    @property
    def name(self):
        return os.path.basename(self.input)

    def to_dict(self):
        return {"input": self.input, "output": self.output, "status": self.status, "reason": self.reason,
                "seconds": round(self.seconds, 3), "report": self.report}


def read_shot_list(path):
    """Shot paths from a text file: one per line, blank lines and ``#`` comments ignored,
    relative paths taken from the list's folder."""
    if not os.path.isfile(path):
        raise BatchError(f"the shot list {path} does not exist")
    base = os.path.dirname(os.path.abspath(path))
    with open(path, encoding="utf-8") as f:
        lines = [line.split("#", 1)[0].strip() for line in f]
    return [os.path.join(base, line) if not os.path.isabs(line) else line for line in lines if line]


def plan(inputs, out_dir):
    """The shots, each with its output ``out_dir/<input's name>``; BatchError when two inputs
    would write one output or an input would be overwritten."""
    if not inputs:
        raise BatchError("no shots given: name .blend files or a --shot-list")
    shots, seen = [], {}
    for path in inputs:
        src = os.path.abspath(path)
        out = os.path.join(os.path.abspath(out_dir), os.path.basename(src))
        if out in seen and seen[out] != src:
            raise BatchError(f"{seen[out]} and {src} would both write {out}: give shots distinct file names")
        if out == src:
            raise BatchError(f"the output {out} would overwrite its input: choose another --out-dir")
        if out not in seen:
            seen[out] = src
            shots.append(Shot(src, out))
    return shots


def record_path(shot):
    return os.path.join(os.path.dirname(shot.output), RECORDS, os.path.basename(shot.output) + ".json")


def _stamp(path):
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def up_to_date(shot, options):
    """Whether the shot's output was baked from its input as it is now, by this add-on version,
    with these options (and is newer than the input)."""
    try:
        with open(record_path(shot), encoding="utf-8") as f:
            record = json.load(f)
        out_stamp, in_stamp = _stamp(shot.output), _stamp(shot.input)
    except (OSError, ValueError):
        return False
    return (record.get("relaxed_hand") == __version__ and record.get("options") == options
            and record.get("input_stamp") == in_stamp and record.get("output_stamp") == out_stamp
            and out_stamp["mtime_ns"] >= in_stamp["mtime_ns"])


def worker_command(override=None):
    """The argv prefix that runs this command line in a new process: ``override`` (a shell-style
    string), else the Blender binary this runs in (``blender -b -c relaxed_hand``), else this
    Python with the package importable (the pip bpy module)."""
    if override:
        return shlex.split(override)
    bpy = sys.modules.get("bpy")
    binary = getattr(getattr(bpy, "app", None), "binary_path", "") if bpy else ""
    if binary and os.path.basename(binary).lower().startswith("blender"):
        return [binary, "-b", "--python-exit-code", "2", "-c", "relaxed_hand"]
    return [sys.executable, "-m", "relaxed_hand_addon"]


def _error_line(stderr, code):
    errors = [line for line in stderr.splitlines() if line.startswith("relaxed_hand: error:")]
    if errors:
        return errors[0][len("relaxed_hand: error:"):].strip()
    lines = [line for line in stderr.splitlines() if line.strip()]
    return (lines[-1].strip() if lines else "") or f"the worker ended with exit status {code}"


class Batch:
    """Runs the shots; ``on_done(shot, done, total)`` after each (in the calling thread)."""

    def __init__(self, shots, options, jobs, command, force=False, env=None, model_cache=None):
        self.shots = shots
        self.model_cache = model_cache
        self.options = options  # the bake options, as the worker's arguments take them
        self.jobs = max(1, int(jobs))
        self.command = command
        self.force = force
        self.env = dict(os.environ if env is None else env)
        if command[1:3] == ["-m", "relaxed_hand_addon"]:
            path = self.env.get("PYTHONPATH", "")
            self.env["PYTHONPATH"] = PACKAGE_PARENT + (os.pathsep + path if path else "")
        self._running = {}
        self._lock = threading.Lock()
        self._stopping = False

    def argv(self, shot, report):
        args = ["bake", shot.input, "-o", shot.output, "--report", report, "--mode", self.options["mode"],
                "--hands", self.options["hands"]]
        if self.options.get("preroll") is not None:
            args += ["--preroll", str(self.options["preroll"])]
        if self.options.get("passive"):
            args += ["--passive", self.options["passive"]]
        if self.model_cache:
            args += ["--model-cache", self.model_cache]
        return self.command + args

    def _run(self, shot):
        t0 = time.perf_counter()
        records = os.path.dirname(record_path(shot))
        os.makedirs(records, exist_ok=True)
        fd, report = tempfile.mkstemp(prefix=".worker_", suffix=".json", dir=records)
        os.close(fd)
        os.unlink(report)
        try:
            if not os.path.isfile(shot.input):
                shot.status, shot.reason = "failed", f"the input file {shot.input} does not exist"
                return shot
            try:
                proc = subprocess.Popen(self.argv(shot, report), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=self.env, start_new_session=True)
            except OSError as exc:
                shot.status, shot.reason = "failed", f"cannot start the worker {self.command[0]!r}: {exc.strerror}"
                return shot
            with self._lock:
                self._running[shot.input] = proc
            out, err = proc.communicate()
            with self._lock:
                self._running.pop(shot.input, None)
            with open(os.path.join(records, os.path.basename(shot.output) + ".log"), "w", encoding="utf-8") as f:
                f.write(out + err)
            if os.path.isfile(report):
                with open(report, encoding="utf-8") as f:
                    shot.report = json.load(f)
            if proc.returncode == 0:
                shot.status = "baked"
                self._write_record(shot)
            else:
                shot.status = "failed"
                shot.reason = "interrupted" if self._stopping else _error_line(err, proc.returncode)
            return shot
        finally:
            shot.seconds = time.perf_counter() - t0
            if os.path.exists(report):
                os.unlink(report)

    def _write_record(self, shot):
        record = {"relaxed_hand": __version__, "options": self.options, "input": shot.input,
                  "input_stamp": _stamp(shot.input), "output_stamp": _stamp(shot.output),
                  "baked_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "report": shot.report}
        path = record_path(shot)
        with open(path + ".tmp", "w", encoding="utf-8") as f:
            json.dump(record, f, indent=1, default=float)
        os.replace(path + ".tmp", path)

    def run(self, on_done=None, on_tick=None):
        """Bake every shot (skipping those up to date unless forced); returns the shots."""
        todo = []
        done = 0
        for shot in self.shots:
            if not self.force and up_to_date(shot, self.options):
                shot.status, shot.reason = "skipped", "up to date"
                with open(record_path(shot), encoding="utf-8") as f:
                    shot.report = json.load(f).get("report", {})
                done += 1
                if on_done:
                    on_done(shot, done, len(self.shots))
            else:
                todo.append(shot)
        pool = ThreadPoolExecutor(max_workers=self.jobs)
        try:
            pending = {pool.submit(self._run, shot) for shot in todo}
            while pending:
                finished, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                for future in finished:
                    done += 1
                    if on_done:
                        on_done(future.result(), done, len(self.shots))
                if on_tick:
                    on_tick(done, len(self.shots))
        except KeyboardInterrupt:
            self.stop()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return self.shots

    def stop(self):
        """Interrupt the running workers (each removes its half-written output) and start no more."""
        self._stopping = True
        with self._lock:
            procs = list(self._running.values())
        for proc in procs:
            try:
                os.killpg(proc.pid, signal.SIGINT)
            except (ProcessLookupError, PermissionError, AttributeError):
                proc.terminate()
        deadline = time.monotonic() + 15.0
        for proc in procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()


def summary(shots, jobs, seconds):
    """The --report of bake-many."""
    counts = {s: sum(1 for shot in shots if shot.status == s) for s in ("baked", "skipped", "failed")}
    return {"relaxed_hand": __version__, "jobs": jobs, "seconds": round(seconds, 3), **counts,
            "shots": [shot.to_dict() for shot in shots]}
