"""DFA learning from labelled traces: our L* (open/closed/hybrid oracles), RPNI, EDSM and SAT
against AALpy's L* (same dataset oracle) and RPNI, and dfa-identify (SAT), on the same data.

Targets: ``F(a & F(b & F(c)))``, the three paper tasks (each game's
``rbil_jax.envs.<game>.TASKS[DEFAULT_TASK]``: Sapientino rgb (LDLf), Minecraft make_bridge,
Breakout left_to_right (LDLf)) compiled with ``rbil_jax.automata.logic``, and random 6-state
DFAs over 4 symbols. For each target, 200 and 1000 training traces (length <= 10) and 1000
held-out test traces; we record states, time, held-out accuracy and BCR, and exact equivalence.

Goals (:data:`SPEEDUPS`; thresholds in ``benchmarks.common.DFA_MIN_SPEEDUP``): our RPNI against
AALpy's (the merging core, and ``learn_dfa`` end to end), our SAT against dfa-identify, our L*
against AALpy's L* on the same (open) oracle.

dfa-identify runs in its own venv (``$BENCH``: a folder of your choice outside the
repository), in a subprocess::

    python -m venv "$BENCH/dfaid" && "$BENCH/dfaid/bin/pip" install dfa-identify
    export RBIL_DFAID_PYTHON="$BENCH/dfaid/bin/python"   # or pass --dfaid-python

It is found with ``--dfaid-python`` (formerly ``--competitor-python``, still accepted) or else
``$RBIL_DFAID_PYTHON``; without either (or where it points at nothing) its column reads
"not installed", the SAT goal "not measured", and the benchmark still succeeds. The result
records dfa-identify's version, not its path. AALpy is a dev dependency of the project.

Run from the repository root::

    python -m benchmarks.dfa_learning --quick              # 200 traces, 1 formula + 2 random
    python -m benchmarks.dfa_learning                      # everything
    python -m benchmarks.dfa_learning --targets random     # random DFAs only (no compiler)
    python -m benchmarks.dfa_learning --smoke              # 2 targets, 200 traces (seconds)
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import time
from typing import Any

import numpy as np

from benchmarks.common import (
    DFA_IDENTIFY,
    LSTAR_MAX_STATES,
    add_competitor_option,
    bench_parser,
    describe_competitor,
    goals_for,
    locate,
    md_table,
    met_text,
    repeat_timing,
    result_mode,
    write_result,
)
from rbil_jax.automata.dfa import DFA, minimize, random_dfa
from rbil_jax.automata.learn import dfa_report, learn_dfa
from rbil_jax.automata.lstar import DatasetEquivalence, dataset_membership
from rbil_jax.automata.passive import build_apta, rpni
from rbil_jax.automata.traces import TraceSet, sample_traces

NAME = "dfa_learning"
RPNI_REPEATS = 7  # median of this many runs, ours and AALpy's alike (a few ms each)
# the speed-up goals (thresholds: benchmarks.common.DFA_MIN_SPEEDUP): goal id -> (our method,
# theirs, our time's key); a speed-up is their time / ours, per case
SPEEDUPS = {
    "rpni_vs_aalpy": ("rpni", "aalpy-rpni", "core_time_s"),
    "rpni_vs_aalpy_end_to_end": ("rpni", "aalpy-rpni", "time_s"),
    "sat_vs_dfaid": ("sat", "dfa-identify", "time_s"),
    "lstar_vs_aalpy": ("lstar-open", "aalpy-lstar-open", "time_s"),
}


class _Capped(Exception):
    pass

SAPIENTINO_LDLF = (
    "<(!bad_beep & !red & !green & !blue)*; red; (!bad_beep & !red & !green & !blue)*; green; "
    "(!bad_beep & !red & !green & !blue)*; blue>tt"
)
# name -> (game module, fallback formula, logic, fluents); a game's formula is its
# ``TASKS[DEFAULT_TASK]`` (the fallback is used only when the module cannot be imported)
FORMULA_TARGETS: dict[str, tuple[str | None, str, str, tuple[str, ...]]] = {
    "F(a&F(b&Fc))": (None, "F(a & F(b & F(c)))", "ltlf", ("a", "b", "c")),
    "sapientino": ("sapientino", SAPIENTINO_LDLF, "ldlf", ("red", "green", "blue", "bad_beep")),
    "minecraft-bridge": (
        "minecraft", "F(iron & F(factory)) & F(wood & F(factory))", "ltlf",
        ("wood", "grass", "iron", "toolshed", "workbench", "factory"),
    ),
    "breakout-columns": (
        "breakout",
        "<(!c0 & !c1 & !c2)*; (c0 & !c1 & !c2); (!c0 & !c1 & !c2)*; (!c0 & c1 & !c2); "
        "(!c0 & !c1 & !c2)*; (!c0 & !c1 & c2)>tt", "ldlf", ("c0", "c1", "c2"),
    ),
}

OURS = [
    ("rpni", "rpni", {}),
    ("edsm", "edsm", {}),
    ("sat", "sat", {}),
    ("lstar-open", "lstar", {"oracle": "open"}),
    ("lstar-closed", "lstar", {"oracle": "closed"}),
    ("lstar-hybrid-rpni", "lstar", {"oracle": "hybrid", "passive": "rpni"}),
    ("lstar-hybrid-sat", "lstar", {"oracle": "hybrid", "passive": "sat"}),
]

# dfa-identify as installed; its clique step (networkx ramsey) recurses deeply, so it runs in
# a thread with a large stack and a high recursion limit (its code is not changed).
DFAID_SCRIPT = r"""
import json, sys, threading, time
from dfa_identify import find_dfa
sys.setrecursionlimit(1_000_000)
threading.stack_size(1 << 29)
d = json.load(sys.stdin)
acc = [tuple(w) for w in d["accepting"]]
rej = [tuple(w) for w in d["rejecting"]]
out = {}
def go():
    t0 = time.perf_counter()
    out["dfa"] = find_dfa(accepting=acc, rejecting=rej)
    out["t"] = time.perf_counter() - t0
th = threading.Thread(target=go)
th.start()
th.join()
dfa = out["dfa"]
pred = []
for w in d["test"]:
    try:
        pred.append(bool(dfa.label(tuple(w))))
    except Exception:
        pred.append(False)  # a symbol absent from the training data: rejecting sink
print(json.dumps({"time_s": out["t"], "states": len(dfa.states()), "pred": pred}))
"""


# --------------------------------------------------------------------------------------------
# targets and data
# --------------------------------------------------------------------------------------------


def _task_formula(module: str | None, fallback: str, logic: str, fluents: tuple):
    """``rbil_jax.envs.<module>.TASKS[DEFAULT_TASK]`` as (formula, logic, fluents, source);
    the fallback when there is no module or it cannot be imported."""
    if module is not None:
        try:
            mod = importlib.import_module(f"rbil_jax.envs.{module}")
        except ImportError:
            mod = None
        if mod is not None:
            task = mod.TASKS[mod.DEFAULT_TASK]
            return (task.formula, task.logic, tuple(task.fluents),
                    f"rbil_jax.envs.{module}.TASKS[{mod.DEFAULT_TASK!r}]")
    return fallback, logic, fluents, "benchmark"


def make_targets(which: str, quick: bool, smoke: bool = False) -> list[dict[str, Any]]:
    targets = []
    if which in ("all", "formulas"):
        from rbil_jax.automata.logic import compile_ldlf, compile_ltlf

        names = list(FORMULA_TARGETS)[: 1 if quick or smoke else None]
        for name in names:
            formula, logic, fluents, source = _task_formula(*FORMULA_TARGETS[name])
            fn = compile_ltlf if logic == "ltlf" else compile_ldlf
            targets.append({
                "name": name, "formula": formula, "logic": logic, "source": source,
                "dfa": minimize(fn(formula, fluents)), "balanced": True,
            })
    if which in ("all", "random"):
        for seed in range(1 if smoke else 2 if quick else 4):
            rng = np.random.default_rng(seed)
            d = minimize(random_dfa(rng, 6, ("p", "q")))
            while d.n_states != 6:  # keep targets with exactly 6 minimal states
                d = minimize(random_dfa(rng, 6, ("p", "q")))
            targets.append({"name": f"random6-s{seed}", "dfa": d, "balanced": False})
    return targets


def symbol_weights(k: int) -> np.ndarray:
    """Step distribution for formula targets: empty 0.3, single fluents 0.5, the rest 0.2,
    so that sequence tasks see positives at all."""
    n = 1 << k
    single = [1 << i for i in range(k)]
    rest = [s for s in range(1, n) if s not in single]
    w = np.zeros(n)
    w[0] = 0.3
    w[single] = 0.5 / k
    if rest:
        w[rest] = 0.2 / len(rest)
    return w / w.sum()


def make_data(target: dict, n: int, seed: int) -> tuple[TraceSet, TraceSet]:
    d: DFA = target["dfa"]
    k = len(d.fluents)
    p = symbol_weights(k) if target["balanced"] else None
    train = sample_traces(d, n, 10, seed=seed, balanced=target["balanced"], p_symbols=p)
    test = sample_traces(d, 1000, 10, seed=seed + 10_000, balanced=target["balanced"],
                         p_symbols=p)
    seen = train.labels()
    test = TraceSet(d.fluents, [w for w in test.positive if w not in seen],
                    [w for w in test.negative if w not in seen])
    return train, test


# --------------------------------------------------------------------------------------------
# competitors
# --------------------------------------------------------------------------------------------


def aalpy_model_table(model, m: int) -> tuple[np.ndarray, np.ndarray]:
    states = [model.initial_state] + [s for s in model.states if s is not model.initial_state]
    index = {id(s): i for i, s in enumerate(states)}
    sink = len(states)
    table = np.full((sink + 1, m), sink, dtype=np.int32)
    for i, s in enumerate(states):
        for a in range(m):
            nxt = s.transitions.get(a)
            if nxt is not None:
                table[i, a] = index[id(nxt)]
    acc = np.array([s.is_accepting for s in states] + [False])
    return table, acc


def local_to_dfa(table: np.ndarray, acc: np.ndarray, alphabet: list[int], fluents) -> DFA:
    """A local-alphabet table (complete) as a minimal DFA over 2**k; other symbols -> sink."""
    from rbil_jax.automata.learn import _expand

    return _expand(table, acc, alphabet, tuple(fluents), "sink", False)


def _local(train: TraceSet) -> tuple[list[int], list, np.ndarray]:
    alphabet = train.alphabet()
    index = {s: i for i, s in enumerate(alphabet)}
    words, labels = train.words_and_labels()
    return alphabet, [tuple(index[s] for s in w) for w in words], labels


def aalpy_rpni(train: TraceSet) -> tuple[DFA, float]:
    from aalpy.learning_algs import run_RPNI

    alphabet, words, labels = _local(train)
    data = [(w, bool(y)) for w, y in zip(words, labels, strict=True)]
    holder = {}

    def go():
        holder["m"] = run_RPNI(data, "dfa", algorithm="gsm", print_info=False)

    t = repeat_timing(go, repeats=RPNI_REPEATS, warmup=1)["median"]
    table, acc = aalpy_model_table(holder["m"], len(alphabet))
    return local_to_dfa(table, acc, alphabet, train.fluents), t


def aalpy_lstar(train: TraceSet, oracle: str = "open") -> tuple[DFA, float, dict]:
    from aalpy.base import SUL, Oracle
    from aalpy.learning_algs import run_Lstar

    alphabet, words, labels = _local(train)
    m = len(alphabet)
    member = dataset_membership(words, labels, oracle)
    eq = DatasetEquivalence(words, labels)

    class DataSUL(SUL):
        def __init__(self):
            super().__init__()
            self.prefix = ()

        def pre(self):
            self.prefix = ()

        def post(self):
            pass

        def step(self, letter):
            if letter is not None:
                self.prefix += (letter,)
            return member(self.prefix)

    class DataOracle(Oracle):
        def find_cex(self, hypothesis):
            if len(hypothesis.states) > LSTAR_MAX_STATES:
                raise _Capped
            table, acc = aalpy_model_table(hypothesis, m)
            return eq(table, acc)

    sul = DataSUL()
    t0 = time.perf_counter()
    try:
        model, data = run_Lstar(list(range(m)), sul, DataOracle(list(range(m)), sul), "dfa",
                                print_level=0, return_data=True)
    except _Capped:
        return None, time.perf_counter() - t0, {}
    t = time.perf_counter() - t0
    table, acc = aalpy_model_table(model, m)
    q = {"membership_total": data.get("queries_learning"), "equivalence_queries": eq.queries}
    return local_to_dfa(table, acc, alphabet, train.fluents), t, q


def dfa_identify(train: TraceSet, test: TraceSet, python: str, timeout: float) -> dict[str, Any]:
    words, labels = test.words_and_labels()
    payload = {
        "accepting": [list(w) for w in train.unique_positive],
        "rejecting": [list(w) for w in train.unique_negative],
        "test": [list(w) for w in words],
    }
    t0 = time.perf_counter()
    try:
        out = subprocess.run([python, "-c", DFAID_SCRIPT], input=json.dumps(payload),
                             capture_output=True, text=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "time_s": timeout}
    except subprocess.CalledProcessError as e:
        return {"status": "error", "error": e.stderr[-400:]}
    res = json.loads(out.stdout.strip().splitlines()[-1])
    pred = np.array(res["pred"], dtype=bool)
    res.update(_scores(pred, labels))
    res["wall_s"] = time.perf_counter() - t0
    res["status"] = "ok"
    del res["pred"]
    return res


def _scores(pred: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    pos, neg = labels, ~labels
    sens = float((pred & pos).sum() / pos.sum()) if pos.any() else None
    spec = float((~pred & neg).sum() / neg.sum()) if neg.any() else None
    bcr = None if sens is None or spec is None else (
        0.0 if sens + spec == 0 else 2 * sens * spec / (sens + spec))
    return {"accuracy": float((pred == labels).mean()) if labels.size else None, "bcr": bcr}


# --------------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------------


def _row_of(rep: dict[str, Any], t: float, extra: dict | None = None) -> dict[str, Any]:
    row = {
        "states": rep["states_learned"],
        "time_s": t,
        "accuracy": rep["accuracy"],
        "bcr": rep["bcr"],
        "equivalent": rep["equivalent"],
    }
    for k in ("membership_total", "membership_unique", "equivalence_queries"):
        if k in rep:
            row[k] = rep[k]
    row.update(extra or {})
    return row


def run(quick: bool, targets: str = "all", dfaid_python: str | None = None,
        smoke: bool = False, dfaid_timeout: float | None = None) -> dict:
    """Every target x size; ``dfaid_python``: dfa-identify's python (else
    ``$RBIL_DFAID_PYTHON``; neither: its rows read "not installed")."""
    quick = quick or smoke
    sizes = [200] if quick else [200, 1000]
    if dfaid_timeout is None:
        dfaid_timeout = 20.0 if smoke else 60.0 if quick else 600.0
    py = locate(DFA_IDENTIFY, dfaid_python)
    cases = []
    for target in make_targets(targets, quick, smoke):
        true = target["dfa"]
        for n in sizes:
            train, test = make_data(target, n, seed=n)
            case: dict[str, Any] = {
                "target": target["name"], "true_states": true.n_states, "n_traces": n,
                "train": train.summary(), "n_test": len(test), "results": {},
            }
            if "formula" in target:
                case["formula"] = target["formula"]
                case["formula_source"] = target["source"]
            for label, alg, opts in OURS:
                if alg == "lstar":
                    t0 = time.perf_counter()
                    try:
                        dfa, info = learn_dfa(train, alg, return_info=True,
                                              max_states=LSTAR_MAX_STATES, **opts)
                    except RuntimeError as e:
                        if "max_states" not in str(e):
                            raise
                        case["results"][label] = {
                            "status": "capped", "time_s": time.perf_counter() - t0,
                            "states": f">{LSTAR_MAX_STATES}"}
                        continue
                else:
                    dfa, info = learn_dfa(train, alg, return_info=True, **opts)
                if alg == "rpni":  # fast: time several runs, like AALpy's below
                    t = repeat_timing(lambda a=alg, o=opts, tr=train: learn_dfa(tr, a, **o),
                                      repeats=RPNI_REPEATS, warmup=1)["median"]
                else:
                    t = info["time_s"]
                rep = dfa_report(dfa, true, test, info)
                case["results"][label] = _row_of(rep, t)
            alphabet, lwords, llabels = _local(train)
            n_sym = len(alphabet)
            case["results"]["rpni"]["core_time_s"] = repeat_timing(
                lambda w=lwords, y=llabels, m=n_sym: rpni(build_apta(w, y, m)),
                repeats=RPNI_REPEATS, warmup=1)["median"]
            dfa, t = aalpy_rpni(train)
            case["results"]["aalpy-rpni"] = _row_of(dfa_report(dfa, true, test), t)
            dfa, t, q = aalpy_lstar(train, "open")
            case["results"]["aalpy-lstar-open"] = (
                {"status": "capped", "time_s": t, "states": f">{LSTAR_MAX_STATES}"}
                if dfa is None else _row_of(dfa_report(dfa, true, test), t, q))
            if py is not None:
                res = dfa_identify(train, test, str(py), dfaid_timeout)
                case["results"]["dfa-identify"] = res
            else:
                case["results"]["dfa-identify"] = {"status": "not installed"}
            cases.append(case)
            print(f"{target['name']} n={n}: " + ", ".join(
                f"{k}={v.get('states')}/{v.get('time_s', float('nan')):.3g}s"
                for k, v in case["results"].items()), file=sys.stderr)
    return {"quick": quick, "smoke": smoke, "targets": targets,
            "dfaid_timeout_s": dfaid_timeout, "cases": cases, "speedups": speedups(cases),
            "competitors": {"dfa-identify": None if py is None
                            else describe_competitor(DFA_IDENTIFY, py)}}


def _ratios(cases: list[dict], ours: str, theirs: str, key: str = "time_s") -> list[float]:
    out = []
    for c in cases:
        a, b = c["results"].get(ours), c["results"].get(theirs)
        if (a and b and a.get("status", "ok") == "ok"
                and b.get("status", "ok") in ("ok", "timeout") and a.get(key, 0) > 0):
            out.append(b["time_s"] / a[key])
    return out


def speedups(cases: list[dict]) -> dict[str, list[float]]:
    """Goal id -> the speed-ups of :data:`SPEEDUPS` over ``cases`` (their time / ours)."""
    return {gid: _ratios(cases, ours, theirs, key)
            for gid, (ours, theirs, key) in SPEEDUPS.items()}


def markdown(result: dict) -> str:
    lines = [f"## DFA learning from labelled traces ({result_mode(result)})",
             ""]
    header = ["target", "traces", "method", "states (true)", "time s", "accuracy", "BCR",
              "equivalent"]
    rows = []
    for c in result["cases"]:
        for method, r in c["results"].items():
            if r.get("status", "ok") != "ok":
                rows.append([c["target"], c["n_traces"], method, "-", r.get("time_s", "-"),
                             "-", "-", r["status"]])
                continue
            rows.append([
                c["target"], c["n_traces"], method, f"{r['states']} ({c['true_states']})",
                r["time_s"], r["accuracy"], r["bcr"], r.get("equivalent", "-"),
            ])
    lines.append(md_table(header, rows))
    lines += ["", "Goals (speedup = their time / our time, per case):", ""]
    grows = [[g["goal"], g["figure"], met_text(g["met"])] for g in goals_for(NAME, result)]
    lines.append(md_table(["goal", "figure (speedup)", "met"], grows))
    lines += [
        "",
        "States: ours and AALpy's are minimal complete DFAs over all 2**k symbols (symbols "
        "unseen in the data go to a rejecting sink); dfa-identify's count is its own DFA over "
        "the data's symbols (no sink). Test traces: 1000 fresh samples minus training traces. "
        "Our RPNI and AALpy's can differ in states on sparse data (merge order: ours is "
        "Oncina & Garcia's, see docs/learning.md), so their times are for different amounts "
        "of merging on the same data. L* runs (ours and AALpy's) stop once a hypothesis "
        f"exceeds {LSTAR_MAX_STATES} states (status capped, time until then).",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = bench_parser(__doc__, NAME, quick_help="200 traces, few targets",
                      smoke_help="2 targets, 200 traces (seconds)")
    ap.add_argument("--targets", choices=["all", "formulas", "random"], default="all")
    add_competitor_option(ap, DFA_IDENTIFY)
    ap.add_argument("--dfaid-timeout", type=float, default=None,
                    help="seconds per dfa-identify run (default 60 with --quick, else 600)")
    args = ap.parse_args()
    result = run(args.quick, args.targets, args.dfaid_python, smoke=args.smoke,
                 dfaid_timeout=args.dfaid_timeout)
    path = write_result(NAME, result, markdown(result))
    print(markdown(result))
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
