"""Each agent's learner in the pipeline (ImitationConfig.expert_algo / learner_algo, rbil run
--expert-algo / --learner-algo): validation naming the culprit, a quick run with the tabular
CRM learner recording each agent's learner and env steps, the CLI's refusal of a bad value."""

from __future__ import annotations

import pytest

from rbil_jax.cli import main
from rbil_jax.learners.presets import learner_preset
from rbil_jax.learners.registry import ALGOS
from rbil_jax.pipeline import ImitationConfig, imitate, stages


def test_unknown_learner_is_refused_naming_the_choices():
    for role in ("expert_algo", "learner_algo"):
        with pytest.raises(ValueError, match=rf"unknown {role} 'magic'.*q_crm"):
            ImitationConfig(**{role: "magic"})
    with pytest.raises(ValueError, match="brax's PPO"):
        ImitationConfig(learner="continuous", learner_algo="q_crm")


def test_a_tabular_learner_needs_the_tabular_protocol(line_game):
    ImitationConfig(game=line_game, learner_algo="dqn_crm")  # not tabular: fine
    for role in ("expert", "learner"):
        with pytest.raises(ValueError, match="tabular_index"):
            ImitationConfig(game=line_game, **{f"{role}_algo": "sarsa_lambda"})


def test_each_role_gets_its_learners_preset():
    cfg = ImitationConfig(expert_algo="sarsa_lambda", learner_algo="q_crm",
                          learner_ppo={"lr": 0.3})
    assert stages.role_config(cfg, "expert") == learner_preset("sarsa_lambda", "sapientino-omni")
    assert stages.role_config(cfg, "learner") == learner_preset(
        "q_crm", "sapientino-diff").replace(lr=0.3)
    quick = ImitationConfig(learner_algo="q_crm", quick=True)
    assert stages.role_config(quick, "learner").env_steps == 16 * 32 * 6
    with pytest.raises(ValueError, match="unknown QCRMConfig option"):
        stages.role_config(ImitationConfig(learner_algo="q_crm", learner_ppo={"clip_eps": 1}),
                           "learner")


@pytest.mark.parametrize("algo", ["q_crm", "rmax_crm"])
def test_quick_learner_run_with_tabular_crm_records_its_learner(tmp_path, algo):
    cfg = ImitationConfig(game="sapientino", quick=True, learner_algo=algo)
    _, true_dfa = stages.true_task(cfg)
    rep = imitate(cfg, out_dir=tmp_path, learned_dfa=true_dfa, artifacts=False)
    assert rep["learner.algorithm"] == rep["learner.trainer"] == algo
    assert rep[f"learner.{algo}"]["num_envs"] == 16
    assert 0 < rep["learner.env_steps"] <= rep["learner.max_env_steps"] == 16 * 32 * 6
    assert 0.0 <= rep["learner.success_rate"] <= 1.0
    assert rep["config.learner_algo"] == algo and (tmp_path / "report.json").exists()


@pytest.mark.slow
def test_quick_run_with_tabular_learners_for_both_agents(tmp_path):
    rep = imitate("sapientino", {"quick": True, "expert_algo": "sarsa_lambda",
                                 "learner_algo": "q_crm"}, out_dir=tmp_path, artifacts=False)
    for role, algo in (("expert", "sarsa_lambda"), ("learner", "q_crm")):
        assert rep[f"{role}.algorithm"] == algo
        assert 0 < rep[f"{role}.env_steps"] <= rep[f"{role}.max_env_steps"] == 16 * 32 * 6
    assert rep.expert.trainer == "sarsa_lambda" and rep.learner.trainer == "q_crm"


def test_cli_refuses_a_bad_learner_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for flag in ("--expert-algo", "--learner-algo"):
        with pytest.raises(SystemExit) as e:
            main(["run", "sapientino", flag, "magic", "--out", "o"])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "invalid choice: 'magic'" in err and all(a in err for a in ALGOS)
    assert main(["run", "sapientino", "--learner", "continuous", "--learner-algo", "q_crm",
                 "--out", "o"]) == 2
    assert "brax's PPO" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
