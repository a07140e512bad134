"""Bad input: every reader (formula, DFA JSON, trace JSON, config, checkpoint) refuses
malformed, oversized or adversarial input with a ``ValueError`` naming the culprit -- never
another exception, a hang or a memory blow-up -- and the CLI answers with exit code 2. The
property tests mutate valid inputs at random (hypothesis)."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rbil_jax.io as rio
from rbil_jax.automata import logic
from rbil_jax.automata.dfa import DFA, MAX_FLUENTS
from rbil_jax.automata.logic import compile_ldlf, compile_ltlf, parse_ltlf
from rbil_jax.automata.traces import TraceSet
from rbil_jax.cli import main
from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.training import load_run, save_run

FAST = settings(max_examples=50, deadline=2000, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
FL = ("a", "b", "c")
LTLF = ["F(a & X b)", "G(a -> F b) & !c", "(a U b) R c", "WX a | N b", "F(a & F(b & F c))",
        "a <-> b <-> c", "last | end", "X(a & (b U (c & last)))"]
LDLF = ["<(!a)*; a; true*; b>tt", "[true*](a -> <true>b)", "<(a?; true)*>end",
        "<a + b; c*>tt & [(!a)*]ff", "<?a; b>tt", "!<a>tt"]
N = logic.MAX_NESTING


def mutations(text: str | bytes):
    """A strategy of ``text`` mutated: characters (bytes) deleted, inserted or replaced, the
    text truncated, or a part repeated."""
    alphabet = st.sampled_from(list(text) + list("()<>[]!&|;*?+UXFGRN ab{}\"0:,-.e") if
                               isinstance(text, str) else [bytes([i]) for i in range(256)])

    def apply(ops):
        out = text
        for kind, pos, piece in ops:
            i = pos % (len(out) + 1)
            if kind == "del":
                out = out[:i] + out[i + 1:]
            elif kind == "ins":
                out = out[:i] + piece + out[i:]
            elif kind == "rep":
                out = out[:i] + piece + out[i + 1:]
            elif kind == "cut":
                out = out[:i]
            else:  # "dup"
                out = out[:i] + out[i:i + 8] * 4 + out[i:]
        return out

    op = st.tuples(st.sampled_from(["del", "ins", "rep", "cut", "dup"]),
                   st.integers(0, 10**6), alphabet)
    return st.lists(op, min_size=1, max_size=6).map(apply)


# --------------------------------------------------------------------------------------------
# formulas
# --------------------------------------------------------------------------------------------

DEEP = [
    ("ltlf", "(" * 5000 + "a" + ")" * 5000),
    ("ltlf", "!" * 5000 + "a"),
    ("ltlf", "X" * 5000 + "a"),
    ("ltlf", "F" * 5000 + "a"),
    ("ltlf", "G " * 3000 + "a"),
    ("ltlf", " U ".join(["a"] * 3000)),
    ("ltlf", " R ".join(["a"] * 3000)),
    ("ldlf", "<a>" * 3000 + "tt"),
    ("ldlf", "[a]" * 3000 + "tt"),
    ("ldlf", "<" + "(" * 3000 + "a" + ")" * 3000 + ">tt"),
    ("ldlf", "<a" + "*" * 5000 + ">tt"),
    ("ldlf", "<" + "(a?;" * 2000 + "a" + ")" * 2000 + ">tt"),
    ("ldlf", "!" * 5000 + "tt"),
]


@pytest.mark.parametrize("kind, formula", DEEP, ids=[f"{k}-{f[:6]}" for k, f in DEEP])
def test_deep_nesting_is_refused_not_a_recursion_error(kind, formula):
    compile_ = compile_ltlf if kind == "ltlf" else compile_ldlf
    with pytest.raises(ValueError, match=f"nests deeper than {N} levels"):
        compile_(formula, FL)


def test_nesting_up_to_the_limit_compiles():
    assert compile_ltlf("X" * (N - 1) + "a", FL).accepts([set()] * (N - 1) + [{"a"}])
    assert compile_ltlf("(" * N + "a" + ")" * N, FL).accepts([{"a"}])
    with pytest.raises(ValueError, match="nests deeper"):
        compile_ltlf("X" * (N + 1) + "a", FL)


def test_long_formulas_and_large_automata_are_refused_quickly():
    long = " & ".join(["(a | b)"] * (logic.MAX_FORMULA_LENGTH // 9 + 1))
    with pytest.raises(ValueError, match=f"at most {logic.MAX_FORMULA_LENGTH}"):
        compile_ltlf(long, FL)
    fits = " & ".join(["(a | b)"] * (logic.MAX_FORMULA_LENGTH // 10 - 1))
    assert len(fits) <= logic.MAX_FORMULA_LENGTH and compile_ltlf(fits, FL).n_states == 3
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="automaton grows past"):
        compile_ltlf("F(a & " + "X " * 16 + "b)", ("a", "b"))  # 2**16 states
    assert time.perf_counter() - t0 < 30


def test_more_fluents_than_a_table_holds_are_refused():
    many = [f"f{i}" for i in range(MAX_FLUENTS + 1)]
    for call in (lambda: compile_ltlf("f0", many), lambda: parse_ltlf("f0", many),
                 lambda: TraceSet(many, [[{"f0"}]]),
                 lambda: DFA.create(np.zeros((1, 2), int), [False], 0, many),
                 lambda: compile_ltlf(" & ".join(f"f{i}" for i in range(40)),
                                      [f"f{i}" for i in range(40)])):
        with pytest.raises(ValueError, match=f"at most {MAX_FLUENTS}"):
            call()


@pytest.mark.parametrize("fluents", [5, None, 3.5, "abc", b"ab", object()])
def test_fluents_must_be_a_sequence_of_names(fluents):
    for call in (lambda: compile_ltlf("a", fluents), lambda: compile_ldlf("<a>tt", fluents),
                 lambda: TraceSet(fluents, [])):
        with pytest.raises(ValueError, match="fluents must be a sequence of names"):
            call()


@pytest.mark.parametrize("formula", [None, 5, b"F a", ["F a"]])
def test_a_formula_must_be_text(formula):
    with pytest.raises(ValueError, match="formula must be a string"):
        compile_ltlf(formula, FL)


@FAST
@given(st.sampled_from(LTLF).flatmap(mutations))
def test_mutated_ltlf_formulas_compile_or_raise_value_error(text):
    try:
        dfa = compile_ltlf(text, FL)
    except ValueError:
        return
    assert dfa.n_states >= 1 and dfa.transitions.shape[1] == 8


@FAST
@given(st.sampled_from(LDLF).flatmap(mutations))
def test_mutated_ldlf_formulas_compile_or_raise_value_error(text):
    try:
        dfa = compile_ldlf(text, FL)
    except ValueError:
        return
    assert dfa.n_states >= 1 and dfa.transitions.shape[1] == 8


# --------------------------------------------------------------------------------------------
# DFA and trace JSON
# --------------------------------------------------------------------------------------------

GOOD_DFA = compile_ltlf("F(a & X b)", FL)
GOOD_TRACES = TraceSet(FL, [[{"a"}, {"b"}], [{"a", "c"}, set(), {"b"}]], [[{"c"}], [3, 1]])
ODD_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.5, 1e308]), st.text(max_size=5),
    st.lists(st.integers(-3, 10), max_size=4), st.dictionaries(st.text(max_size=3),
                                                               st.integers(), max_size=2))


def _with_leaf(obj, path, value):
    """``obj`` (nested lists / dicts) with the node at index path ``path`` replaced."""
    if not path or not isinstance(obj, dict | list) or not obj:
        return value
    keys = list(obj) if isinstance(obj, dict) else list(range(len(obj)))
    k = keys[path[0] % len(keys)]
    new = dict(obj) if isinstance(obj, dict) else list(obj)
    new[k] = _with_leaf(obj[k], path[1:], value)
    return new


def _reads(read, data: bytes, tmp_path) -> None:
    path = tmp_path / "input.json"
    path.write_bytes(data)
    try:
        read(str(path))
    except ValueError:
        pass


@FAST
@given(mutations(GOOD_DFA.to_json().encode()))
def test_mutated_dfa_files_load_or_raise_value_error(tmp_path, data):
    _reads(DFA.from_json, data, tmp_path)


@FAST
@given(st.lists(st.integers(0, 50), min_size=1, max_size=4), ODD_VALUES)
def test_dfa_json_with_a_wrong_value_anywhere_raises_value_error(path, value):
    bad = _with_leaf(GOOD_DFA.to_dict(), path, value)
    try:
        DFA.from_dict(json.loads(json.dumps(bad)))
    except ValueError:
        pass


@FAST
@given(mutations(json.dumps(GOOD_TRACES.to_dict()).encode()))
def test_mutated_trace_files_load_or_raise_value_error(tmp_path, data):
    _reads(TraceSet.load, data, tmp_path)


@FAST
@given(st.lists(st.integers(0, 50), min_size=1, max_size=5), ODD_VALUES)
def test_trace_json_with_a_wrong_value_anywhere_raises_value_error(path, value):
    bad = _with_leaf(GOOD_TRACES.to_dict(), path, value)
    try:
        TraceSet.from_dict(json.loads(json.dumps(bad)))
    except ValueError:
        pass


BAD_FILES = {
    "binary": (bytes(range(256)) * 4, "not UTF-8"),
    "truncated": (GOOD_DFA.to_json().encode()[:40], "not valid JSON"),
    "empty": (b"", "not valid JSON"),
    "NaN": (b'{"fluents": ["a"], "initial": NaN}', "NaN"),
    "Infinity": (b'{"positive": [[Infinity]]}', "Infinity"),
    "deep": (b"[" * 200_000 + b"]" * 200_000, "nests too deeply"),
    "a list": (b"[1, 2]", "must be a JSON object"),
}


@pytest.mark.parametrize("case", BAD_FILES)
@pytest.mark.parametrize("reader", ["dfa", "traces"])
def test_bad_files_are_refused_naming_the_file(tmp_path, case, reader):
    data, why = BAD_FILES[case]
    path = tmp_path / f"{case}.json"
    path.write_bytes(data)
    read = DFA.from_json if reader == "dfa" else TraceSet.load
    with pytest.raises(ValueError, match=why) as info:
        read(str(path))
    assert case in str(info.value) or why == "must be a JSON object"


def test_oversized_and_missing_files_are_refused(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(json.dumps(list(range(100))))
    with pytest.raises(ValueError, match="larger than 50 bytes"):
        rio.read_json(path, max_bytes=50)
    assert rio.read_json(path) == list(range(100))
    with pytest.raises(ValueError, match="cannot read"):
        rio.read_json(tmp_path / "absent.json")


def test_huge_state_numbers_in_a_dfa_are_refused():
    d = GOOD_DFA.to_dict()
    for bad in ({**d, "initial": 10**30}, {**d, "transitions": [[10**30] * 8] * 3}):
        with pytest.raises(ValueError, match="out of range"):
            DFA.from_dict(bad)


# --------------------------------------------------------------------------------------------
# the config
# --------------------------------------------------------------------------------------------

FIELDS = [f for f in ImitationConfig.__dataclass_fields__ if f != "game"]


@FAST
@given(st.sampled_from(FIELDS), ODD_VALUES)
def test_a_config_with_any_odd_value_is_built_or_refused_with_value_error(name, value):
    try:
        cfg = ImitationConfig.from_dict({"game": "sapientino", "quick": True, name: value})
    except ValueError as e:
        assert name in str(e) or "unknown" in str(e) or "formula" in str(e).lower()
        return
    assert cfg.digest() == ImitationConfig.from_dict(cfg.to_dict()).digest()


@pytest.mark.parametrize("fields, why", [
    ({"epsilon": math.nan}, "epsilon must be a finite number"),
    ({"goal_reward": math.inf}, "goal_reward must be a finite number"),
    ({"n_episodes": 1.5}, "n_episodes must be an integer"),
    ({"n_episodes": True}, "n_episodes must be an integer"),
    ({"n_episodes": 10**12}, r"n_episodes must be in \[1, "),
    ({"seed": 2**70}, "seed must be an integer"),
    ({"expert_ppo": [1, 2]}, "expert_ppo must be a dict"),
    ({"expert_ppo": {"bogus": 1}}, r"unknown PPO option\(s\) \['bogus'\]"),
    ({"learner_ppo": {"lr": math.nan}}, "lr must be a positive finite number"),
    ({"quick": "yes"}, "quick must be a boolean"),
    ({"game": 3}, "game must be a string"),
    ({"formula": "(" * 3000 + "red" + ")" * 3000}, "nests deeper"),
    ({"bogus": 1}, r"unknown config field\(s\) \['bogus'\]"),
])
def test_config_errors_name_the_field(fields, why):
    with pytest.raises(ValueError, match=why):
        ImitationConfig.from_dict({"game": "sapientino", **fields})
    with pytest.raises(ValueError, match="a config must be a dict"):
        ImitationConfig.from_dict([("game", "sapientino")])


# --------------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------------

TEMPLATE = {"params": {"w": np.zeros((2, 3), np.float32), "b": np.ones(3, np.float32)},
            "update": np.int32(4), "key": np.zeros(2, np.uint32)}
METRICS = {"goal_success": np.array([0.0, np.nan, 1.0]), "env_steps": np.arange(3)}


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "run.msgpack"
    save_run(path, TEMPLATE, METRICS)
    return path.read_bytes()


def test_a_checkpoint_round_trips(tmp_path, checkpoint_bytes):
    path = tmp_path / "c.msgpack"
    path.write_bytes(checkpoint_bytes)
    runner, metrics = load_run(path, TEMPLATE)
    np.testing.assert_array_equal(runner["params"]["b"], TEMPLATE["params"]["b"])
    np.testing.assert_array_equal(metrics["goal_success"], METRICS["goal_success"])
    tree = tmp_path / "t.msgpack"
    rio.save_checkpoint(tree, TEMPLATE)
    np.testing.assert_array_equal(rio.load_checkpoint(tree, TEMPLATE)["params"]["w"],
                                  TEMPLATE["params"]["w"])


@FAST
@given(data=st.data())
def test_mutated_checkpoints_load_or_raise_value_error(tmp_path, checkpoint_bytes, data):
    mutated = data.draw(mutations(checkpoint_bytes[:400]) if data.draw(st.booleans())
                        else mutations(checkpoint_bytes))
    path = tmp_path / "m.msgpack"
    path.write_bytes(mutated)
    try:
        runner, metrics = load_run(path, TEMPLATE)
    except ValueError:
        return
    assert runner["params"]["w"].shape == (2, 3)


@pytest.mark.parametrize("case", ["truncated", "binary", "empty", "other shape", "other kind",
                                  "missing"])
def test_bad_checkpoints_are_refused_naming_the_file(tmp_path, checkpoint_bytes, case):
    path = tmp_path / f"{case.replace(' ', '_')}.msgpack"
    if case == "other shape":
        save_run(path, {**TEMPLATE, "params": {**TEMPLATE["params"], "w": np.zeros((3, 3))}},
                 METRICS)
    elif case == "other kind":
        save_run(path, {**TEMPLATE, "update": np.float32(4)}, METRICS)
    elif case != "missing":
        path.write_bytes({"truncated": checkpoint_bytes[:-20], "empty": b"",
                          "binary": bytes(range(256))}[case])
    with pytest.raises(ValueError, match=path.name) as info:
        load_run(path, TEMPLATE)
    if case == "other shape":
        assert "['params']['w']" in str(info.value) and "[3, 3]" in str(info.value)
    if case in ("truncated", "binary", "empty"):
        with pytest.raises(ValueError, match=path.name):
            rio.load_checkpoint(path, TEMPLATE)


# --------------------------------------------------------------------------------------------
# the command line: exit code 2, one line
# --------------------------------------------------------------------------------------------


def _cli_cases(tmp_path):
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(256)))
    cut = tmp_path / "cut.json"
    cut.write_text(GOOD_DFA.to_json()[:30])
    deep = "(" * 3000 + "a" + ")" * 3000
    return {
        "deep formula": ["compile", deep, "--fluents", "a,b"],
        "too many fluents": ["compile", "f0", "--fluents", ",".join(f"f{i}" for i in
                                                                    range(40))],
        "binary dfa": ["show", str(binary)],
        "truncated dfa": ["show", str(cut)],
        "binary traces": ["learn", str(binary)],
        "run: deep formula": ["run", "sapientino", "--formula", "(" * 3000 + "red" + ")" * 3000,
                              "--out", str(tmp_path / "r1")],
        "run: binary traces": ["run", "sapientino", "--traces", str(binary),
                               "--out", str(tmp_path / "r2")],
        "run: truncated dfa": ["run", "sapientino", "--dfa", str(cut), "--out",
                               str(tmp_path / "r3")],
        "run: no episodes": ["run", "sapientino", "--episodes", "-3", "--out",
                             str(tmp_path / "r4")],
        "run: huge seed": ["run", "sapientino", "--seed", str(2**70), "--out",
                           str(tmp_path / "r5")],
        "run: chunk 0": ["run", "sapientino", "--chunk-updates", "0", "--out",
                         str(tmp_path / "r6")],
    }


def test_the_cli_answers_bad_input_with_exit_code_2(tmp_path, capsys):
    for name, argv in _cli_cases(tmp_path).items():
        assert main(argv) == 2, name
        err = capsys.readouterr().err
        assert err.startswith("rbil: error: ") and err.count("\n") == 1, (name, err)
    assert not any((tmp_path / f"r{i}").exists() for i in range(1, 7))  # nothing written


def test_resume_over_a_corrupt_config_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    for text in ("[1, 2]", '{"digest": ', "\x00\x01"):
        (out / "config.json").write_text(text)
        assert main(["run", "sapientino", "--quick", "--out", str(out), "--resume"]) == 2
        assert "config.json" in capsys.readouterr().err
