"""Kill and resume: ``rbil run GAME --quick`` killed (SIGKILL) at random moments of every stage,
then rerun with ``--resume`` until it finishes; its ``report.json`` must equal an uninterrupted
run's (wall times and versions aside), and no partial or corrupt file may be left in the run
folder after any kill.

How: a first, uninterrupted run gives the report to compare with and the timeline of its
segments: ``startup`` (process start to the expert stage: imports, config, true DFA), the
stages ``expert``, ``traces``, ``dfa`` (learning, held-out accuracy, confidence), ``learner``,
``verdict``, and ``artifacts`` (from ``report.json`` being written to the exit: DOT, PNG, GIF).
Each kill picks a segment (round robin over a shuffled order, so every segment gets its share)
and a uniform offset within that segment's duration; the run is watched (its plain progress
lines, and ``report.json`` for ``artifacts``) and killed that long after the segment starts.
Kills are grouped into chains, one fresh run folder each, in segment order: the fresh run
takes the first kill, each ``--resume`` the next, a last ``--resume`` finishes. A kill lands in
the segment the run was actually in when the signal went (the tally counts those); a resumed
run that skips the planned segment (written before) is killed in the first later one it runs;
a run that finishes first is a miss, and missed kills are planned again in further chains. A
run killed before it wrote ``config.json`` holds nothing to resume, and is rerun as it was
started (``rbil run --resume`` refuses a folder without a run).

After every kill the folder is checked (:func:`check_folder`): each ``*.json`` parses as strict
JSON, ``metrics.jsonl`` is whole lines of strict JSON, each ``*.msgpack`` checkpoint restores,
PNG / GIF / SVG / DOT files are complete, and nothing else is there but the ``.*.tmp`` files of
interrupted atomic writes (which the next run removes; after the last run none may be left).

The runs use ``--chunk-updates 2`` (the quick budget's 6 PPO updates in three checkpointed
chunks, so kills land between checkpoints too) and the persistent JAX compilation cache
(``$JAX_COMPILATION_CACHE_DIR``, default a folder in the system's temporary folder).

    python -m benchmarks.kill_resume            # 21 kills (3 chains of 7)
    python -m benchmarks.kill_resume --quick    # 3 kills
    python -m benchmarks.kill_resume --smoke    # 1 kill
    python -m benchmarks.kill_resume --kills 40 --seed 5 --game sapientino
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

NAME = "kill_resume"
SEGMENTS = ("startup", "expert", "traces", "dfa", "learner", "verdict", "artifacts")
# the progress line that starts each stage segment, in a fresh and in a resumed run
EVENTS = {
    "expert": re.compile(r"stage 1/5"),
    "traces": re.compile(r"stage 2/5"),
    "dfa": re.compile(r"stage 3/5|learned DFA: resumed"),
    "learner": re.compile(r"stage 4/5"),
    "verdict": re.compile(r"stage 5/5"),
}
EXTRA_ARGS = ("--chunk-updates", "2")
VOLATILE = ("timings_s", "versions", "time_s")  # report keys that may differ between runs
TMP = re.compile(r"\..+\.tmp")  # what rbil_jax.io's atomic writes leave when interrupted
KILLED = -signal.SIGKILL


@dataclasses.dataclass
class Run:
    """One process of ``rbil run``: what it printed, when each segment began (seconds after
    its start), how it ended (``returncode``; ``-9`` killed) and where a kill landed."""

    returncode: int
    events: dict[str, float]
    output: str
    wall_s: float
    killed_in: str | None = None
    killed_at: float | None = None


@dataclasses.dataclass(frozen=True)
class Kill:
    """A planned kill: ``offset`` seconds after ``segment`` begins."""

    segment: str
    offset: float


def command(game: str, seed: int, out: Path, resume: bool,
            extra: tuple[str, ...] = EXTRA_ARGS) -> list[str]:
    """The ``rbil run`` command line (``python -m rbil_jax.cli run ...``)."""
    cmd = [sys.executable, "-m", "rbil_jax.cli", "run", game, "--quick", "--seed", str(seed),
           "--out", str(out), *extra]
    return cmd + (["--resume"] if resume else [])


def run_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The runs' environment: unbuffered output and a persistent JAX compilation cache."""
    env = dict(os.environ if base is None else base)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("JAX_COMPILATION_CACHE_DIR",
                   os.path.join(tempfile.gettempdir(), "rbil_jax_test_cache"))
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    return env


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return None


class _Watch:
    """Follows a running ``rbil run``: its lines and the time each segment began."""

    def __init__(self, proc: subprocess.Popen, out: Path):
        self.proc, self.t0 = proc, time.perf_counter()
        self.events: dict[str, float] = {"startup": 0.0}
        self.lines: list[str] = []
        self.report = out / "report.json"
        self._report_before = _mtime(self.report)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def now(self) -> float:
        return time.perf_counter() - self.t0

    def _read(self) -> None:
        for line in self.proc.stdout:
            t = self.now()
            self.lines.append(line)
            for seg, pattern in EVENTS.items():
                if pattern.search(line):
                    self.events[seg] = t

    def poll(self) -> None:
        """Note ``report.json`` being (re)written: the ``artifacts`` segment begins."""
        if "artifacts" not in self.events and _mtime(self.report) != self._report_before:
            self.events["artifacts"] = self.now()

    def segment(self) -> str:
        """The segment the run is in now (the last one begun)."""
        self.poll()
        return max(self.events, key=self.events.get)

    def finish(self, killed_in: str | None = None, killed_at: float | None = None) -> Run:
        rc = self.proc.wait()
        wall = self.now()
        self._reader.join(timeout=30)
        return Run(rc, dict(self.events), "".join(self.lines), wall, killed_in, killed_at)


def spawn(cmd: list[str], out: Path, env: dict[str, str]) -> _Watch:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, cwd=Path(__file__).resolve().parents[1])
    return _Watch(proc, out)


def run_to_end(cmd: list[str], out: Path, env: dict[str, str]) -> Run:
    """Run ``cmd`` uninterrupted, noting when each segment began."""
    w = spawn(cmd, out, env)
    while w.proc.poll() is None:
        w.poll()
        time.sleep(0.005)
    return w.finish()


def run_and_kill(cmd: list[str], out: Path, env: dict[str, str], kill: Kill) -> Run:
    """Run ``cmd`` and SIGKILL it ``kill.offset`` s after its ``kill.segment`` begins, or the
    first later segment, when a resumed run skips that one (a run that ends first is not
    killed)."""
    w = spawn(cmd, out, env)
    deadline = None
    targets = SEGMENTS[SEGMENTS.index(kill.segment):]
    while w.proc.poll() is None:
        w.poll()
        begun = [w.events[s] for s in targets if s in w.events]
        if deadline is None and begun:
            deadline = min(begun) + kill.offset
        if deadline is not None and w.now() >= deadline:
            seg, at = w.segment(), w.now()
            w.proc.send_signal(signal.SIGKILL)
            return w.finish(seg, at)
        time.sleep(0.002)
    return w.finish()


def durations(events: dict[str, float], total: float) -> dict[str, float]:
    """Each segment's duration from the times the segments began (the last ends at
    ``total``)."""
    begun = sorted((t, s) for s, t in events.items())
    ends = [t for t, _ in begun[1:]] + [total]
    return {s: max(end - t, 0.05) for (t, s), end in zip(begun, ends, strict=True)}


def plan(n_kills: int, spans: dict[str, float], rng: random.Random,
         per_chain: int = len(SEGMENTS)) -> list[list[Kill]]:
    """``n_kills`` kills in chains of at most ``per_chain``: segments in round robin over a
    shuffled order of ``spans``' segments, each at a uniform offset within the segment's
    duration (up to 90 % of it, so that timing noise keeps the kill inside), each chain in
    segment order."""
    order = [s for s in SEGMENTS if s in spans]
    picks: list[str] = []
    while len(picks) < n_kills:
        rng.shuffle(order)
        picks += order
    kills = [Kill(s, rng.uniform(0.0, 0.9 * spans[s])) for s in picks[:n_kills]]
    chains = [kills[i:i + per_chain] for i in range(0, n_kills, per_chain)]
    rank = {s: i for i, s in enumerate(SEGMENTS)}
    return [sorted(c, key=lambda k: (rank[k.segment], k.offset)) for c in chains]


# --------------------------------------------------------------------------------------------
# the folder's files: complete and well-formed
# --------------------------------------------------------------------------------------------


def _refuse(token: str) -> Any:
    raise ValueError(f"non-strict JSON constant {token}")


def _check_msgpack(data: bytes) -> None:
    from flax import serialization

    state = serialization.msgpack_restore(data)
    if set(state) != {"runner", "metrics"}:
        raise ValueError(f"keys {sorted(state)}")
    lengths = {len(v) for v in state["metrics"].values()}
    if len(lengths) > 1:
        raise ValueError(f"metrics of unequal lengths {sorted(lengths)}")


def _check_jsonl(data: bytes) -> None:
    text = data.decode("utf-8")
    if text and not text.endswith("\n"):
        raise ValueError("a partial last line")
    for i, line in enumerate(text.splitlines(), 1):
        try:
            json.loads(line, parse_constant=_refuse)
        except ValueError as e:
            raise ValueError(f"line {i}: {e}") from e


CHECKS = {
    ".json": lambda b: json.loads(b.decode("utf-8"), parse_constant=_refuse),
    ".jsonl": _check_jsonl,
    ".msgpack": _check_msgpack,
    ".png": lambda b: _ends(b, b"\x89PNG", b"IEND\xaeB`\x82"),
    ".gif": lambda b: _ends(b, b"GIF8", b";"),
    ".svg": lambda b: _ends(b, b"<", b"</svg>\n"),
    ".dot": lambda b: _ends(b, b"digraph", b"}\n"),
}


def _ends(data: bytes, head: bytes, tail: bytes) -> None:
    if not (data.startswith(head) and data.endswith(tail)):
        raise ValueError(f"truncated (no {tail!r} at the end)")


def check_folder(out: Path, finished: bool = False) -> list[str]:
    """What is wrong with the files of run folder ``out``: a partial, corrupt or unexpected
    file (``.*.tmp`` files of interrupted writes are expected, except after a ``finished``
    run). Returns one line per problem (empty: all well)."""
    problems = []
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        rel = path.relative_to(out)
        if TMP.fullmatch(path.name):
            if finished:
                problems.append(f"{rel}: temporary file left by a finished run")
            continue
        check = CHECKS.get(path.suffix)
        if check is None:
            problems.append(f"{rel}: unexpected file")
            continue
        try:
            check(path.read_bytes())
        except Exception as e:  # noqa: BLE001 - any failure to read back is the finding
            problems.append(f"{rel}: {type(e).__name__}: {e}")
    return problems


def stable(report: Any) -> Any:
    """``report`` without the keys that may differ between runs (:data:`VOLATILE`)."""
    if isinstance(report, dict):
        return {k: stable(v) for k, v in report.items() if k not in VOLATILE}
    if isinstance(report, list):
        return [stable(v) for v in report]
    return report


def differences(a: Any, b: Any, where: str = "") -> list[str]:
    """The dotted keys where ``a`` and ``b`` differ (at most a few per branch)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}.{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += differences(a[k], b[k], f"{where}.{k}")
        return out
    return [] if a == b else [f"{where or '.'}: {str(a)[:60]} != {str(b)[:60]}"]


# --------------------------------------------------------------------------------------------
# chains of kills, the whole experiment
# --------------------------------------------------------------------------------------------


def _rerun(game: str, seed: int, out: Path, extra: tuple[str, ...]) -> list[str]:
    """The next run of a chain: ``--resume`` once the folder holds a run (``config.json``),
    else the fresh command again (a run killed before it wrote anything)."""
    return command(game, seed, out, (out / "config.json").exists(), extra)


def chain(game: str, seed: int, out: Path, kills: list[Kill], env: dict[str, str],
          expected: dict, extra: tuple[str, ...] = EXTRA_ARGS) -> dict[str, Any]:
    """A fresh run in ``out`` killed as ``kills`` say (one kill per run), then resumed to the
    end. Returns ``{"kills": [...], "problems": [...]}``: per kill where it was planned and
    where it landed (``None``: the run finished first), and every problem found (a corrupt
    file after a kill, a failed run, a report that differs from ``expected``)."""
    shutil.rmtree(out, ignore_errors=True)
    records: list[dict[str, Any]] = []
    problems: list[str] = []
    for kill in kills:
        cmd = _rerun(game, seed, out, extra)
        r = run_and_kill(cmd, out, env, kill)
        rec = {"planned": kill.segment, "offset_s": round(kill.offset, 3),
               "resume": "--resume" in cmd, "landed": r.killed_in,
               "at_s": None if r.killed_at is None else round(r.killed_at, 3)}
        records.append(rec)
        if r.returncode not in (0, KILLED):
            problems.append(f"a run exited {r.returncode}: {r.output[-2000:]}")
            return {"kills": records, "problems": problems}
        if r.returncode == KILLED:
            problems += [f"after a kill in {r.killed_in}: {p}" for p in check_folder(out)]
    r = run_to_end(_rerun(game, seed, out, extra), out, env)
    if r.returncode != 0:
        problems.append(f"the last --resume exited {r.returncode}: {r.output[-2000:]}")
        return {"kills": records, "problems": problems}
    problems += check_folder(out, finished=True)
    got = stable(json.loads((out / "report.json").read_text()))
    problems += [f"report differs: {d}" for d in differences(expected, got)]
    return {"kills": records, "problems": problems}


def baseline(game: str, seed: int, out: Path, env: dict[str, str],
             extra: tuple[str, ...] = EXTRA_ARGS) -> tuple[dict, dict[str, float], float]:
    """An uninterrupted run: ``(stable report, segment durations, wall seconds)``.

    Raises:
      RuntimeError: the run failed.
    """
    cache = Path(env.get("JAX_COMPILATION_CACHE_DIR", ""))
    report = None
    for _ in range(2):  # again when the first compiled (its timeline is then mostly compiles)
        before = _count(cache)
        shutil.rmtree(out, ignore_errors=True)
        r = run_to_end(command(game, seed, out, False, extra), out, env)
        if r.returncode != 0:
            raise RuntimeError(f"the uninterrupted run exited {r.returncode}: "
                               f"{r.output[-2000:]}")
        problems = check_folder(out, finished=True)
        if problems:
            raise RuntimeError(f"the uninterrupted run left bad files: {problems}")
        again = stable(json.loads((out / "report.json").read_text()))
        if report is not None and again != report:
            raise RuntimeError(f"two uninterrupted runs differ: {differences(report, again)}")
        report = again
        if _count(cache) == before:
            break
    return report, durations(r.events, r.wall_s), r.wall_s


def _count(folder: Path) -> int:
    return sum(1 for _ in folder.iterdir()) if folder.is_dir() else 0


def experiment(n_kills: int, game: str = "sapientino", seed: int = 3, kill_seed: int = 0,
               work: Path | None = None, extra: tuple[str, ...] = EXTRA_ARGS,
               per_chain: int = len(SEGMENTS)) -> dict[str, Any]:
    """The whole harness: a baseline run, then ``n_kills`` kills in chains (:func:`plan`,
    :func:`chain`) in folders under ``work`` (default a temporary folder, removed after).
    Returns the result: the tally of kills per segment they landed in, the misses, the
    baseline's segment durations, each chain's kills and every problem found."""
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="rbil_kill_resume_")) if work is None else Path(work)
    env = run_env()
    try:
        expected, spans, base_s = baseline(game, seed, tmp / "baseline", env, extra)
        formats = checkpoint_formats(tmp / "baseline" / "checkpoints" / "expert.msgpack")
        rng, chains = random.Random(kill_seed), []
        for _ in range(3):  # kills a finished run missed are planned again (twice at most)
            missing = n_kills - sum(k["landed"] is not None for c in chains for k in c["kills"])
            if missing <= 0:
                break
            chains += [chain(game, seed, tmp / f"chain{len(chains) + i}", kills, env,
                             expected, extra)
                       for i, kills in enumerate(plan(missing, spans, rng, per_chain))]
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)
    landed = [k["landed"] for c in chains for k in c["kills"]]
    tally = Counter(s for s in landed if s is not None)
    shown = command(game, seed, Path("D"), False, extra)[2:]  # after the python executable
    return {
        "game": game, "seed": seed, "kill_seed": kill_seed, "command": "python -m " +
        " ".join(shown), "kills_planned": n_kills, "kills": sum(tally.values()),
        "missed": landed.count(None), "tally": {s: tally.get(s, 0) for s in SEGMENTS},
        "segments_s": {s: round(v, 3) for s, v in spans.items()},
        "baseline_s": round(base_s, 2), "checkpoint_formats": formats, "chains": chains,
        "problems": [p for c in chains for p in c["problems"]],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def checkpoint_formats(path: Path, repeats: int = 7) -> dict[str, Any]:
    """Save and restore times (median ms, the two taking turns) and files per checkpoint of
    the run's own checkpoint at ``path`` (the expert's runner state and metrics): as the
    pipeline writes it (one msgpack file, :func:`rbil_jax.io.atomic_write_bytes`) and with
    orbax-checkpoint's ``StandardCheckpointer`` (``None`` when orbax is not installed)."""
    import statistics

    from flax import serialization

    from rbil_jax.io import atomic_write_bytes

    state = serialization.msgpack_restore(path.read_bytes())
    work = Path(tempfile.mkdtemp(prefix="rbil_ckpt_"))
    try:
        import orbax.checkpoint as ocp
    except ImportError:
        ocp = None

    def msgpack_once(i: int) -> tuple[float, float, int]:
        p = work / f"m{i}.msgpack"
        t0 = time.perf_counter()
        atomic_write_bytes(p, serialization.msgpack_serialize(state))
        t1 = time.perf_counter()
        serialization.msgpack_restore(p.read_bytes())
        return t1 - t0, time.perf_counter() - t1, 1

    def orbax_once(i: int) -> tuple[float, float, int]:
        p, ck = work / f"o{i}", ocp.StandardCheckpointer()
        t0 = time.perf_counter()
        ck.save(p, state)
        ck.wait_until_finished()
        t1 = time.perf_counter()
        ck.restore(p, state)
        return t1 - t0, time.perf_counter() - t1, sum(q.is_file() for q in p.rglob("*"))

    kinds = {"msgpack": msgpack_once, **({"orbax": orbax_once} if ocp else {})}
    runs: dict[str, list] = {k: [] for k in kinds}
    try:
        for i in range(repeats + 1):  # the first of each is a warm-up
            for k, once in kinds.items():
                runs[k].append(once(i))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    out: dict[str, Any] = {"bytes": len(path.read_bytes()), "orbax": None}
    for k, rs in runs.items():
        rs = rs[1:]
        out[k] = {"save_ms": round(statistics.median(r[0] for r in rs) * 1e3, 1),
                  "restore_ms": round(statistics.median(r[1] for r in rs) * 1e3, 1),
                  "files": rs[0][2]}
    if ocp is not None:
        import importlib.metadata as md

        out["orbax"]["version"] = md.version("orbax-checkpoint")
    return out


def markdown(r: dict[str, Any]) -> str:
    from benchmarks.common import md_table

    rows = [[s, r["segments_s"].get(s, "-"), r["tally"][s]] for s in SEGMENTS]
    ok = not r["problems"]
    lines = [
        f"## {NAME}\n",
        f"`{r['command']}` (then `--resume`) killed with SIGKILL at random moments: "
        f"**{r['kills']} kills** delivered ({r['kills_planned']} planned, {r['missed']} missed: "
        f"the run had finished), in {len(r['chains'])} chain(s) of one fresh run folder each. "
        f"After every kill each file of the folder was complete and well-formed (strict JSON, "
        f"whole JSONL lines, restorable checkpoints, whole PNG/GIF/DOT), and every chain's "
        f"last `--resume` wrote a `report.json` equal to the uninterrupted run's (wall times "
        f"and versions aside): **{'yes, all' if ok else 'NO'}**"
        + ("." if ok else f" ({len(r['problems'])} problems, see the JSON)."),
        "",
        md_table(["segment", "uninterrupted run (s)", "kills landed"], rows),
        "",
        f"Uninterrupted run {r['baseline_s']} s; the whole harness {r['wall_s']} s.",
    ]
    f = r.get("checkpoint_formats") or {}
    if f.get("orbax"):
        m, o = f["msgpack"], f["orbax"]
        lines += ["", f"Checkpoint format (the run's expert checkpoint, {f['bytes']:,} bytes, "
                  f"median of the two taking turns): one msgpack file written atomically, as "
                  f"the pipeline does, saves in {m['save_ms']} ms and restores in "
                  f"{m['restore_ms']} ms; orbax-checkpoint {o['version']}'s "
                  f"StandardCheckpointer takes {o['save_ms']} ms and {o['restore_ms']} ms and "
                  f"writes {o['files']} files. Orbax's strengths (sharded arrays, several "
                  f"hosts, asynchronous saves) do not apply to a one-host runner state of this "
                  f"size, so the pipeline keeps its one-file checkpoints."]
    return "\n".join(lines)


def run(kills: int, game: str = "sapientino", seed: int = 3, kill_seed: int = 0,
        quick: bool = False, smoke: bool = False) -> dict[str, Any]:
    """The benchmark's result (:func:`experiment` plus the mode flags)."""
    return {**experiment(kills, game, seed, kill_seed), "quick": quick, "smoke": smoke}


def main() -> int:
    from benchmarks.common import bench_parser, write_result

    p = bench_parser(__doc__, NAME, quick_help="3 kills", smoke_help="1 kill (harness check)")
    p.add_argument("--kills", type=int, default=None, help="kills in all (default 21)")
    p.add_argument("--game", default="sapientino")
    p.add_argument("--seed", type=int, default=3, help="the runs' seed")
    p.add_argument("--kill-seed", type=int, default=0, help="the seed of the kill moments")
    a = p.parse_args()
    kills = a.kills or (1 if a.smoke else 3 if a.quick else 21)
    result = run(kills, a.game, a.seed, a.kill_seed, a.quick, a.smoke)
    write_result(NAME, result, markdown(result), smoke=a.smoke)
    print(markdown(result))
    for problem in result["problems"]:
        print(f"PROBLEM: {problem}", file=sys.stderr)
    return 1 if result["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
