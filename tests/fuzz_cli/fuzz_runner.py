"""Run fuzz cases as subprocesses under a memory limit and check the CLI's invariant.

Each case runs ``python -m puppetcap ARGS`` in a folder of its own, with ``RLIMIT_AS``
set in ``preexec_fn`` and its peak resident memory measured (``os.wait4``). The invariant:

- exit 2 with exactly one line on stderr and no traceback, or exit 0 with valid output
  (the case's validator); after a signal, exit 130/143 (or 0 if the run finished first);
- nothing partial: every output the case names is either absent, an earlier output left
  byte for byte as it was, or (exit 0) valid; no temporary file or folder is left behind;
- peak memory under :data:`MEMORY_BOUND`.
"""

from __future__ import annotations

import hashlib
import os
import re
import resource
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

#: Address-space limit of every case (bytes): a runaway allocation fails instead of
#: taking the machine.
ADDRESS_SPACE_LIMIT = 8 * 1024**3
#: Peak resident memory a case may reach (bytes).
MEMORY_BOUND = 1536 * 1024**2
#: Seconds a case may run before it counts as a hang.
CASE_TIMEOUT = 150.0
#: Names of temporaries the atomic writers use: ``.NAME.XXXX.tmp``, ``.NAME.XXXX.old``,
#: ``.NAME.XXXX.SUFFIX`` (a dot-file with a random part).
TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?$|\.tmp$|\.old$")

Validator = Callable[[Path], str | None]


@dataclass
class Case:
    """One bad (or borderline) input.

    Attributes
    ----------
    command : str
        The command it exercises (``"db build"``), for the table.
    kind : str
        The kind of input (``"byte mutation"``, ``"numeric extreme"``...), for the table.
    args : list of str
        Arguments after ``puppetcap``; relative paths are in the case's own folder.
    outputs : list of str
        Final output paths (relative) to check for partial files.
    valid : callable, optional
        Given the case folder, None if the outputs of an exit-0 run are valid, else what
        is wrong. Without it exit 0 is accepted only if ``allow_success``.
    allow_success : bool
        Whether exit 0 may be right (with ``valid`` checking the outputs).
    expect_failure : bool
        Exit 2 is required (a listed case that must be refused).
    setup : callable, optional
        Prepares the case folder (earlier outputs, read-only folders, ...).
    signal_after : float, optional
        Seconds after start to send ``signum``.
    signum : int
    """

    command: str
    kind: str
    args: list[str]
    outputs: list[str] = field(default_factory=list)
    valid: Validator | None = None
    allow_success: bool = True
    expect_failure: bool = False
    setup: Callable[[Path], None] | None = None
    signal_after: float | None = None
    signum: int = signal.SIGTERM
    note: str = ""


@dataclass
class Outcome:
    """What a case did and whether it kept the invariant."""

    case: Case
    returncode: int
    stderr: str
    seconds: float
    peak_bytes: int
    problems: list[str]

    @property
    def ok(self) -> bool:
        """True if the invariant held."""
        return not self.problems


def _digest(path: Path) -> str | None:
    if path.is_file():
        return hashlib.sha256(path.read_bytes()).hexdigest()
    if path.is_dir():
        h = hashlib.sha256()
        for p in sorted(path.rglob("*")):
            h.update(str(p.relative_to(path)).encode())
            if p.is_file() and not p.is_symlink():
                h.update(p.read_bytes())
        return h.hexdigest()
    return None


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_LIMIT, ADDRESS_SPACE_LIMIT))
    os.setsid()


def _leftovers(folder: Path, before: set[str]) -> list[str]:
    found = []
    for p in folder.rglob("*"):
        rel = str(p.relative_to(folder))
        if rel in before:
            continue
        if TEMPORARY.search(p.name):
            found.append(rel)
        elif p.name.startswith("gen-") and p.parent.name != "current":
            link = p.parent / "current"
            if link.is_symlink() and os.readlink(link) != p.name:
                found.append(rel)
    return found


def run_case(case: Case, folder: Path, env: dict[str, str]) -> Outcome:
    """Run one case in ``folder`` (created) and check the invariant."""
    folder.mkdir(parents=True, exist_ok=True)
    if case.setup is not None:
        case.setup(folder)
    before = {str(p.relative_to(folder)) for p in folder.rglob("*")}
    earlier = {name: _digest(folder / name) for name in case.outputs}
    stderr_path = folder.parent / f"{folder.name}.stderr"
    start = time.monotonic()
    with open(stderr_path, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "puppetcap", *case.args],
            cwd=folder,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
            preexec_fn=_limit_memory,
        )
        signalled = False
        status = None
        rusage = None
        while True:
            pid, status, rusage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            elapsed = time.monotonic() - start
            if case.signal_after is not None and not signalled and elapsed >= case.signal_after:
                os.kill(proc.pid, case.signum)
                signalled = True
            if elapsed > CASE_TIMEOUT:
                os.killpg(proc.pid, signal.SIGKILL)
                os.wait4(proc.pid, 0)
                proc.returncode = -9
                stderr = stderr_path.read_text(errors="replace")
                return Outcome(
                    case,
                    -9,
                    stderr,
                    elapsed,
                    0,
                    [f"hang: still running after {CASE_TIMEOUT:.0f} s"],
                )
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.monotonic() - start
    peak = int(rusage.ru_maxrss) * 1024 if rusage is not None else 0
    code = proc.returncode
    stderr = stderr_path.read_text(errors="replace")
    stderr_path.unlink()
    problems: list[str] = []
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if "Traceback" in stderr:
        problems.append("traceback on stderr")
    interrupted = case.signal_after is not None and code in (130, 143, -case.signum)
    if code == 2:
        if len(lines) != 1 or stderr.count("\n") != 1 or not stderr.endswith("\n"):
            problems.append(
                f"exit 2 with {stderr.count(chr(10))} stderr lines ({len(lines)} not blank), "
                "expected exactly one"
            )
    elif code == 0:
        if case.expect_failure:
            problems.append("exit 0 where the input must be refused (exit 2)")
        elif not case.allow_success and case.valid is None:
            problems.append("exit 0 for an input that must be refused")
        elif case.valid is not None:
            problem = case.valid(folder)
            if problem:
                problems.append(f"exit 0 but invalid output: {problem}")
    elif not interrupted:
        problems.append(f"exit code {code}, expected 0 or 2")
    for name in case.outputs:
        now = _digest(folder / name)
        if code != 0 and now != earlier[name]:
            # a signal after the output was renamed into place: it must be whole and valid
            if interrupted and now is not None and case.valid is not None:
                problem = case.valid(folder)
                if problem:
                    problems.append(f"interrupted, and the output is not whole: {problem}")
                continue
            what = "an earlier output was changed" if earlier[name] else "a partial output was left"
            problems.append(f"{what}: {name}")
    left = _leftovers(folder, before)
    if left:
        problems.append(f"left behind: {', '.join(sorted(left)[:3])}")
    if peak > MEMORY_BOUND:
        problems.append(
            f"peak memory {peak / 1024**2:.0f} MiB over {MEMORY_BOUND / 1024**2:.0f} MiB"
        )
    return Outcome(case, code, stderr, seconds, peak, problems)


def run_cases(cases: Sequence[Case], root: Path, data: Path, workers: int = 2) -> list[Outcome]:
    """Run every case (``workers`` at a time), each in ``root/NNN``."""
    env = dict(os.environ)
    env["PUPPETCAP_DATA"] = str(data)
    env["PYTHONHASHSEED"] = "0"
    env.pop("PUPPETCAP_MEMORY_LIMIT", None)
    env["COLUMNS"] = "200"
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [
            pool.submit(run_case, case, root / f"{k:03d}", env) for k, case in enumerate(cases)
        ]
        return [f.result() for f in futures]


def table(outcomes: Sequence[Outcome]) -> str:
    """Commands by kinds of input, with counts (passed/total where any failed)."""
    kinds = sorted({o.case.kind for o in outcomes})
    commands = list(dict.fromkeys(o.case.command for o in outcomes))
    total: Counter[tuple[str, str]] = Counter()
    passed: Counter[tuple[str, str]] = Counter()
    for o in outcomes:
        total[o.case.command, o.case.kind] += 1
        passed[o.case.command, o.case.kind] += o.ok
    width = max(len(c) for c in commands) + 2
    heads = [k.replace(" ", "\n", 1).split("\n") for k in kinds]
    col = [max(8, *(len(h) for h in head)) + 1 for head in heads]
    lines = []
    for row in range(2):
        cells = [(h[row] if row < len(h) else "").rjust(c) for h, c in zip(heads, col, strict=True)]
        lines.append("".ljust(width) + "".join(cells) + ("   all" if row == 1 else ""))
    for command in commands:
        cells = []
        for kind, c in zip(kinds, col, strict=True):
            n, ok = total[command, kind], passed[command, kind]
            cells.append(("" if n == 0 else str(n) if ok == n else f"{ok}/{n}").rjust(c))
        n_all = sum(total[command, k] for k in kinds)
        lines.append(command.ljust(width) + "".join(cells) + f"{n_all:6d}")
    sums = [sum(total[c, k] for c in commands) for k in kinds]
    lines.append(
        "all".ljust(width)
        + "".join(str(s).rjust(c) for s, c in zip(sums, col, strict=True))
        + f"{len(outcomes):6d}"
    )
    n_ok = sum(o.ok for o in outcomes)
    lines.append(f"{n_ok} of {len(outcomes)} cases kept the invariant")
    return "\n".join(lines)


def failures(outcomes: Sequence[Outcome]) -> str:
    """One paragraph per failed case."""
    out = []
    for o in outcomes:
        if not o.ok:
            tail = o.stderr.strip().splitlines()[-3:]
            out.append(
                f"[{o.case.command} / {o.case.kind}] puppetcap {' '.join(o.case.args)}\n"
                f"  exit {o.returncode}: {'; '.join(o.problems)}\n  stderr: {' | '.join(tail)}"
            )
    return "\n".join(out)
