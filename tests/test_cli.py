"""The ``rbil`` command: bad input exits with code 2 and writes nothing; ``learn`` writes a DFA."""

from __future__ import annotations

import json

import pytest

from rbil_jax.automata.dfa import DFA
from rbil_jax.cli import main


def run_cli(args, capsys):
    code = main(args)
    return code, capsys.readouterr()


@pytest.mark.parametrize(
    "args,message",
    [
        (["run", "sapientino", "--task", "nope"], "unknown task 'nope'"),
        (["run", "sapientino", "--formula", "F(red & F purple)"], "unknown atom 'purple'"),
        (["run", "sapientino", "--formula", "<tt*; red", "--logic", "ldlf"], "LDLf syntax"),
        (["run", "sapientino", "--import", "no_such_module_xyz"], "--import no_such_module"),
        (["run", "breakout", "--learner", "continuous"], "exists for sapientino only"),
        (["run", "sapientino", "--refine-rounds", "99"], r"refine_rounds must be in [0, 50]"),
        (["run", "sapientino", "--oracle", "vote", "--dfa-options", '{"noise": 0.7}'],
         "noise must be a number in [0, 0.5)"),
        (["run", "sapientino", "--dfa-options", "[1]"], "--dfa-options must be a JSON object"),
        (["run", "sapientino", "--dfa-options", "{"], "--dfa-options is not valid JSON"),
        (["run", "sapientino", "--dfa-options", '{"time_limit": 5}'],
         "unknown options ['time_limit'] for 'lstar'"),
        (["run", "sapientino", "--dfa-options", '{"noise": 0.1}'],
         "options ['noise'] are for oracle='vote'"),
        (["run", "sapientino", "--label-noise", "0.1"],
         "noise-tolerant form is --algorithm lstar --oracle vote"),
        (["run", "minecraft", "--fluent-noise", "0.1"],
         "noise-tolerant form is --algorithm maxsat"),
        (["run", "minecraft", "--algorithm", "maxsat", "--dfa-options", '{"time_limit": -1}'],
         "time_limit"),
        (["run", "sapientino", "--traces", "missing.json"], "cannot read"),
        (["learn", "missing.json"], "cannot read"),
        (["show", "missing.json"], "cannot read"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out = run_cli(args + (["--out", "o"] if args[0] == "run" else []), capsys)
    assert code == 2
    assert message in out.err
    assert list(tmp_path.iterdir()) == []


def test_cli_unknown_game_and_algorithm_exit_2(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "chess", "--out", "o"]) == 2
    assert "unknown game 'chess'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["run", "sapientino", "--algorithm", "magic"])
    assert e.value.code == 2
    assert list(tmp_path.iterdir()) == []


def test_cli_rejects_a_dfa_over_other_fluents(tmp_path, capsys, monkeypatch):
    from rbil_jax.automata.logic import compile_ltlf

    monkeypatch.chdir(tmp_path)
    compile_ltlf("F(x & F y)", ("x", "y")).to_json("other.json")
    code, out = run_cli(["run", "sapientino", "--dfa", "other.json", "--out", "o"], capsys)
    assert code == 2
    assert "fluents" in out.err
    assert not (tmp_path / "o").exists()


def test_cli_rejects_an_inconsistent_trace_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = {"fluents": ["red", "green", "blue", "bad_beep"], "drop_empty": True,
           "positive": [[1]], "negative": [[1]]}
    (tmp_path / "t.json").write_text(json.dumps(bad))
    code, out = run_cli(["learn", "t.json"], capsys)
    assert code == 2 and "both positive and negative" in out.err


def test_cli_learn_writes_a_dfa(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ok = {"fluents": ["a", "b"], "drop_empty": False, "positive": [[1, 2], [1, 0, 2]],
          "negative": [[], [2], [2, 1], [1]]}
    (tmp_path / "t.json").write_text(json.dumps(ok))
    code, out = run_cli(["learn", "t.json", "--algorithm", "sat", "--out", "d.json"], capsys)
    assert code == 0
    dfa = DFA.from_json("d.json")
    assert dfa.accepts([{"a"}, {"b"}]) and not dfa.accepts([{"b"}])
    assert "distinct DFAs)" in out.out and "up to the first acceptance" not in out.out
    code, out = run_cli(["learn", "t.json", "--until-accept", "--folds", "2"], capsys)
    assert code == 0 and "distinct DFAs, up to the first acceptance)" in out.out


def test_cli_learn_passes_the_learners_options(tmp_path, capsys, monkeypatch):
    """``rbil learn --oracle vote --options '{"noise": ...}'``: the vote's bound decides, a
    bad option exits 2 and writes nothing."""
    monkeypatch.chdir(tmp_path)
    # [a] twice positive, never negative: a majority, but not beyond a 20% flip rate
    noisy = {"fluents": ["a", "b"], "drop_empty": False, "conflicts": "keep",
             "positive": [[1, 2]] * 9 + [[1]] * 2, "negative": [[1, 2]]}
    (tmp_path / "t.json").write_text(json.dumps(noisy))
    for options, accepts_a in ((None, True), ('{"noise": 0.2}', False)):
        args = ["learn", "t.json", "--algorithm", "lstar", "--oracle", "vote", "--out", "d.json",
                "--no-confidence"] + (["--options", options] if options else [])
        code, _ = run_cli(args, capsys)
        assert code == 0
        dfa = DFA.from_json("d.json")
        assert dfa.accepts([{"a"}, {"b"}]) and dfa.accepts([{"a"}]) == accepts_a
    (tmp_path / "d.json").unlink()
    code, out = run_cli(["learn", "t.json", "--algorithm", "lstar", "--oracle", "vote",
                         "--options", '{"noise": 0.9}', "--out", "d.json"], capsys)
    assert code == 2 and "noise must be a number in [0, 0.5)" in out.err
    assert not (tmp_path / "d.json").exists()


# --------------------------------------------------------------------------------------------
# the persistent compile cache of rbil run / rbil sweep
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("environ, want", [
    ({"RBIL_COMPILE_CACHE": "/c/x", "XDG_CACHE_HOME": "/xdg"}, "/c/x"),
    ({"RBIL_COMPILE_CACHE": "off"}, None),
    ({"RBIL_COMPILE_CACHE": "0"}, None),
    ({"XDG_CACHE_HOME": "/xdg"}, "/xdg/rbil_jax/xla"),
])
def test_compile_cache_dir_from_the_environment(environ, want):
    from rbil_jax.cli import compile_cache_dir

    assert compile_cache_dir(environ) == want


def test_compile_cache_default_is_under_home(monkeypatch, tmp_path):
    from rbil_jax.cli import compile_cache_dir

    monkeypatch.setenv("HOME", str(tmp_path))
    assert compile_cache_dir({}) == str(tmp_path / ".cache" / "rbil_jax" / "xla")


def test_run_and_sweep_turn_the_cache_on_and_keep_a_chosen_one(monkeypatch, tmp_path, capsys):
    import jax

    import rbil_jax.cli as cli

    calls = []
    monkeypatch.setattr(cli, "use_compile_cache", lambda: calls.append(1))
    assert main(["run", "sapientino", "--task", "nope", "--out", str(tmp_path / "r")]) == 2
    assert main(["sweep", "sapientino", "--tasks", "nope", "--out", str(tmp_path / "s")]) == 2
    assert main(["show", str(tmp_path / "missing.json")]) == 2
    assert len(calls) == 2 and not (tmp_path / "r").exists()
    monkeypatch.undo()
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setenv("RBIL_COMPILE_CACHE", str(tmp_path / "cache"))
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert cli.use_compile_cache() == str(tmp_path / "cache")
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cache")
        jax.config.update("jax_compilation_cache_dir", "/chosen")
        assert cli.use_compile_cache() == "/chosen"  # a cache already chosen is kept
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_cli_run_terminate_on_goes_over_the_games_default(tmp_path, capsys, monkeypatch):
    """``--terminate-on`` sets the training bolts' termination; without it a game's default
    holds (Breakout's ``accept_or_fail``, the pipeline's ``accept`` elsewhere); a value not
    among the choices exits with code 2."""
    import rbil_jax.pipeline as pipeline

    seen = []
    monkeypatch.setattr(pipeline, "imitate", lambda cfg, **kw: seen.append(cfg.terminate_on))
    for game, flag, want in (("breakout", [], "accept_or_fail"),
                             ("breakout", ["--terminate-on", "accept"], "accept"),
                             ("minecraft", [], "accept"),
                             ("minecraft", ["--terminate-on", "accept_or_fail"], "accept_or_fail")):
        assert main(["run", game, "--quick", "--out", str(tmp_path / f"{game}{len(seen)}"),
                     *flag]) == 0
        assert seen[-1] == want
    with pytest.raises(SystemExit) as e:
        main(["run", "breakout", "--terminate-on", "never"])
    assert e.value.code == 2
