"""Many `npr-post` invocations in one child process, each under a memory and a time limit.

Starting `python -m npr_post` costs about 0.35 s (imports, a GL context); a folder of hostile
files costs that once per file. `run_batch` starts one child that imports npr_post once and
runs `npr_post.cli.main(argv)` for every job in turn:

- the child limits its own address space (RLIMIT_AS, set before it imports anything), so a
  decompression bomb fails there and never in the pytest process;
- each job runs under `signal.alarm(seconds)` with SIGALRM's default action: a job stuck
  inside C++ (OpenEXR's decoder) cannot catch it, and the child dies;
- each job's stdout and stderr are captured at the file-descriptor level (the OpenEXR binding
  writes from C++, past sys.stderr) into files of its own;
- before a job starts the child records "start", after it "done" with the exit code, in a
  results file that survives the child's death.

When the child dies (segfault, abort, SIGALRM, the kernel's OOM killer) the parent reads which
job was running, reports that job as crashed with the signal and whatever the job had written,
and starts a fresh child on the jobs not yet run, so one crash never hides the files after it.

    results = run_batch({"bad.exr": ["inspect", "bad.exr"]})
    results["bad.exr"].code, results["bad.exr"].err

A job's result reads like `subprocess.run`'s: `code` is the exit code, or −signal when the
child died in that job (then `crashed` says how).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

MEMORY_BYTES = 3 * 2**30  # address space for a child reading hostile files
JOB_SECONDS = 90  # per job
STARTUP_SECONDS = 60  # the child's imports, before its first job


@dataclass(frozen=True)
class Result:
    code: int  # the exit code main() returned; −signal when the child died in this job
    out: str
    err: str
    crashed: str | None = None  # how the child died in this job, or None

    @property
    def returncode(self) -> int:  # subprocess.CompletedProcess's name, for assertions read alike
        return self.code

    @property
    def stdout(self) -> str:
        return self.out

    @property
    def stderr(self) -> str:
        return self.err

    def describe(self) -> str:
        """One line for an assertion message."""
        head = self.crashed or f"exit {self.code}"
        return f"{head}; stderr: {self.err[-500:]!r}"


def run_batch(jobs: dict, *, memory_bytes: int = MEMORY_BYTES, seconds: int = JOB_SECONDS,
              env: dict | None = None, entry: str = "npr_post.cli:main") -> dict:
    """Run every job (any hashable key → `npr-post` argv) and return key → Result, in as few
    children as crashes allow. `entry` ("module:function", called with the argv list, returning
    the exit code) is the CLI; tests of this runner swap in `fake_cli`. Raises RuntimeError when
    a child makes no progress at all (a broken environment, not a bad file)."""
    argvs = {key: [str(a) for a in argv] for key, argv in jobs.items()}
    results: dict = {}
    full_env = dict(os.environ, **(env or {}))
    with tempfile.TemporaryDirectory(prefix="npr_post_batch_") as work:
        remaining = list(argvs)
        round_ = 0
        while remaining:
            folder = Path(work) / f"child{round_}"
            folder.mkdir()
            round_ += 1
            (folder / "jobs.json").write_text(json.dumps([[str(key), argvs[key]] for key in remaining]))
            command = [sys.executable, str(Path(__file__).resolve()), "--child", str(folder),
                       str(memory_bytes), str(seconds), entry]
            child = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=full_env)
            try:
                child_out, child_err = child.communicate(timeout=STARTUP_SECONDS + seconds * len(remaining))
                hung = False
            except subprocess.TimeoutExpired:  # only if alarm() failed to fire; belt and braces
                child.kill()
                child_out, child_err = child.communicate()
                hung = True
            started, finished = _read_records(folder)
            for index, record in finished.items():
                results[remaining[index]] = Result(record["code"], _text(folder, index, "out"),
                                                _text(folder, index, "err"))
            running = [i for i in started if i not in finished]
            if running:
                index = running[0]
                key = remaining[index]
                code = child.returncode
                if hung:
                    how = "the child hung and was killed by the parent"
                elif code == -signal.SIGALRM:
                    how = f"timed out after {seconds} s (SIGALRM)"
                elif code < 0:
                    how = f"the child died of {signal.Signals(-code).name}"
                else:
                    how = f"the child exited with {code} inside the job (os._exit or a fatal error)"
                results[key] = Result(code, _text(folder, index, "out"), _text(folder, index, "err"), how)
            elif not finished:
                raise RuntimeError(f"the batch child died before its first job (exit {child.returncode}): "
                                   f"{child_err[-2000:]}{child_out[-500:]}")
            # A child that died between two jobs leaves no job running: the next child goes on.
            remaining = [key for key in remaining if key not in results]
    return results


def _read_records(folder: Path):
    started, finished = [], {}
    path = folder / "results.jsonl"
    if not path.exists():
        return started, finished
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # a line cut short by the child's death
            continue
        if record["event"] == "start":
            started.append(record["index"])
        else:
            finished[record["index"]] = record
    return started, finished


def _text(folder: Path, index: int, stream: str) -> str:
    path = folder / f"{index}.{stream}"
    return path.read_bytes().decode("utf-8", "replace") if path.exists() else ""


# ---------------------------------------------------------------- the child


def fake_cli(argv) -> int:
    """A stand-in CLI for testing this runner: `ok TEXT` prints TEXT on stdout and, like C++
    code, on fd 2 past sys.stderr; `segv` and `abort` kill the child, `exit N` ends it with N;
    `sleep S` outlasts the alarm; `allocate GIB` asks for memory the limit refuses (an uncaught MemoryError)."""
    import time

    verb, *rest = argv
    if verb == "ok":
        print(rest[0])
        os.write(2, f"from C: {rest[0]}\n".encode())
        return int(rest[1]) if len(rest) > 1 else 0
    if verb == "segv":
        os.kill(os.getpid(), signal.SIGSEGV)
    if verb == "abort":
        os.abort()
    if verb == "exit":
        os._exit(int(rest[0]))
    if verb == "sleep":
        time.sleep(float(rest[0]))
    if verb == "allocate":
        bytearray(int(float(rest[0]) * 2**30))
    return 0


def _child(folder: Path, memory_bytes: int, seconds: int, entry: str) -> None:
    import resource

    # Before any import: numpy, moderngl and the GL driver live under the same limit.
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # a stuck job ends the child, even inside C++
    import ctypes
    import faulthandler
    import importlib
    import traceback

    libc = ctypes.CDLL(None)
    module, _, function = entry.partition(":")
    main = getattr(importlib.import_module(module), function)

    jobs = json.loads((folder / "jobs.json").read_text())
    records = os.open(folder / "results.jsonl", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    saved = os.dup(1), os.dup(2)

    def record(**fields):
        os.write(records, (json.dumps(fields) + "\n").encode())

    def flush():
        sys.stdout.flush()
        sys.stderr.flush()
        libc.fflush(None)  # C stdio buffers (C++ iostreams are synced to them)

    faulthandler.enable()  # a segfault leaves the Python stack in that job's stderr (fd 2)
    for index, (key, argv) in enumerate(jobs):
        out = os.open(folder / f"{index}.out", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(folder / f"{index}.err", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        flush()
        os.dup2(out, 1)
        os.dup2(err, 2)
        record(event="start", index=index, key=key)
        signal.alarm(seconds)
        try:
            code = main(argv)
        except SystemExit as exc:  # what `python -m npr_post` would exit with
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # an exception main() let through: Python would print it and exit 1
            traceback.print_exc()
            code = 1
        signal.alarm(0)
        flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(out)
        os.close(err)
        record(event="done", index=index, key=key, code=0 if code is None else int(code))


if __name__ == "__main__" and sys.argv[1:2] == ["--child"]:
    _child(Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
