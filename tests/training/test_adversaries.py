"""Adversaries: shapes, parameter counts, equivariance, causality, errors, training, checkpoints, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from app.cli import main as cli_main
from training.adversary.data import make_datasets, split_indices, synthetic_episodes
from training.adversary.networks import (
    LSTMAdversary,
    RandomGuess,
    ScalableLSTM,
    ZhengCNN,
    build_adversary,
    load_adversary,
    save_adversary,
)
from training.adversary.train import (
    TrainConfig,
    adversary_loss,
    evaluate_adversary,
    train_adversary,
)
from training.checkpoint import CheckpointError, save_checkpoint


def positions(b: int = 3, t: int = 51, n: int = 6, seed: int = 0) -> torch.Tensor:
    return torch.randn(b, t, n, 2, generator=torch.Generator().manual_seed(seed))


def test_parameter_counts_match_the_paper():
    assert ScalableLSTM(hidden=12).num_params() == 936
    assert LSTMAdversary(n_agents=6).num_params() == 2574
    assert ZhengCNN(n_agents=6, steps=51).num_params() == 109_286
    assert RandomGuess().num_params() == 0


def test_output_shapes():
    x = positions()
    assert ScalableLSTM()(x).shape == (3, 51, 6)
    assert LSTMAdversary()(x).shape == (3, 51, 6)
    assert ZhengCNN().eval()(x).shape == (3, 1, 6)
    assert RandomGuess()(x).shape == (3, 51, 6)
    p = ScalableLSTM().predict_proba(x)
    assert torch.allclose(p.sum(-1), torch.ones(3, 51), atol=1e-5)


def test_permuting_agents_permutes_scalable_lstm_outputs():
    torch.manual_seed(0)
    model = ScalableLSTM().eval()
    x = positions(4, 30, 6)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    with torch.no_grad():
        out, out_perm = model(x), model(x[:, :, perm])
    assert torch.allclose(out[:, :, perm], out_perm, atol=1e-5)
    assert not torch.allclose(out, out_perm, atol=1e-3)  # the outputs do depend on which agent is where


@pytest.mark.parametrize("n", [3, 12])
def test_scalable_lstm_runs_at_other_team_sizes(n):
    out = ScalableLSTM()(positions(2, 51, n))
    assert out.shape == (2, 51, n)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("model", [ScalableLSTM(), LSTMAdversary()], ids=lambda m: m.name)
def test_temporal_models_predict_from_the_frames_so_far(model):
    # Logits at step t use frames 0..t only: a partial trajectory gives the same first steps.
    x = positions(2, 51, 6)
    with torch.no_grad():
        full, part = model(x), model(x[:, :10])
    assert part.shape == (2, 10, 6)
    assert torch.allclose(full[:, :10], part, atol=1e-5)
    assert model(x[:, :1]).shape == (2, 1, 6)


def test_wrong_shapes_give_clear_errors():
    with pytest.raises(ValueError, match=r"\(B, T, n, 2\)"):
        ScalableLSTM()(torch.randn(2, 51, 6))
    with pytest.raises(ValueError, match=r"\(B, T, n, 2\)"):
        ScalableLSTM()(torch.randn(2, 51, 6, 3))
    with pytest.raises(ValueError, match="float"):
        ScalableLSTM()(torch.zeros(2, 51, 6, 2, dtype=torch.long))
    with pytest.raises(ValueError, match=r"\(B, T, 6, 2\)"):
        LSTMAdversary(n_agents=6)(positions(2, 51, 5))
    with pytest.raises(ValueError, match=r"\(B, 51, 6, 2\)"):
        ZhengCNN()(positions(2, 30, 6))
    with pytest.raises(ValueError, match=r"\(B, 51, 6, 2\)"):
        ZhengCNN()(positions(2, 51, 8))
    with pytest.raises(ValueError, match="torch tensor"):
        ScalableLSTM()(np.zeros((2, 51, 6, 2), np.float32))
    with pytest.raises(ValueError, match="unknown adversary"):
        build_adversary("transformer")


def test_loss_counts_every_step():
    logits = torch.zeros(2, 5, 4)
    logits[:, :, 1] = 10.0
    right, wrong = adversary_loss(logits, torch.tensor([1, 1])), adversary_loss(logits, torch.tensor([0, 0]))
    assert right < 1e-3 and wrong > 9.0


def test_linear_step_weights_count_late_steps_more():
    leader = torch.tensor([1])
    early_wrong = torch.zeros(1, 4, 3)
    early_wrong[0, :, 1] = 10.0
    early_wrong[0, 0, 1], early_wrong[0, 0, 0] = 0.0, 10.0  # wrong at the first step only
    late_wrong = early_wrong.flip(1)  # wrong at the last step only
    assert torch.isclose(adversary_loss(early_wrong, leader), adversary_loss(late_wrong, leader))
    early, late = adversary_loss(early_wrong, leader, "linear"), adversary_loss(late_wrong, leader, "linear")
    assert torch.isclose(late / early, torch.tensor(4.0), rtol=1e-3)  # weights 1..4 (mean 2.5)
    right = torch.zeros(1, 4, 3)
    right[..., 1] = 10.0
    assert adversary_loss(right, leader, "linear") < 1e-3
    with pytest.raises(ValueError, match="step_weights"):
        adversary_loss(right, leader, "cubic")
    with pytest.raises(ValueError, match="step_weights"):
        train_adversary(synthetic_episodes(10, steps=5, seed=0), TrainConfig(step_weights="cubic"), progress=False)


def test_slot_shuffle_moves_the_label_with_the_leader():
    from training.adversary.train import shuffle_slots

    x = positions(8, 5, 6)
    leader = torch.arange(8) % 6
    shuffled, new_leader = shuffle_slots(x, leader, torch.Generator().manual_seed(0))
    idx = torch.arange(8)
    assert torch.equal(shuffled[idx, :, new_leader], x[idx, :, leader])
    assert not torch.equal(shuffled, x)


def test_split_is_disjoint_and_seeded():
    tr, va = split_indices(100, 0.2, seed=3)
    assert len(va) == 20 and len(tr) == 80
    assert sorted(np.concatenate([tr, va]).tolist()) == list(range(100))
    assert np.array_equal(va, split_indices(100, 0.2, seed=3)[1])
    with pytest.raises(ValueError):
        split_indices(10, 1.0, seed=0)


def test_short_training_spots_an_obvious_leader(tmp_path):
    train, test = synthetic_episodes(200, steps=20, seed=0), synthetic_episodes(100, steps=20, seed=1)
    cfg = TrainConfig(model="scalable_lstm", epochs=10, lr=1e-2, seed=0)
    result = train_adversary(train, cfg, run_dir=tmp_path, progress=False, test=test)
    assert result.metrics["test_accuracy"] >= 0.9
    assert result.metrics["params"] == 936
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "scalars.csv").is_file()
    # The checkpoint rebuilds the same model.
    loaded = load_adversary(tmp_path / "checkpoint.pt")
    x = torch.as_tensor(test.positions[:5])
    with torch.no_grad():
        assert torch.allclose(loaded(x), result.model(x), atol=1e-6)
    assert loaded.metrics["test_accuracy"] == result.metrics["test_accuracy"]


def test_cnn_trains_on_the_final_step():
    train, test = synthetic_episodes(200, steps=20, seed=0), synthetic_episodes(100, steps=20, seed=1)
    result = train_adversary(train, TrainConfig(model="cnn", epochs=10, lr=1e-2), progress=False, test=test)
    assert result.model.steps == 21 and result.model.n_agents == 6  # filled in from the data
    assert result.metrics["test_accuracy"] >= 0.7
    assert len(result.metrics["test_accuracy_per_step"]) == 1


def test_random_guess_is_at_chance():
    ep = synthetic_episodes(3000, steps=5, seed=2)
    m = evaluate_adversary(RandomGuess(seed=0), ep)
    assert abs(m["accuracy"] - 1 / 6) < 0.03
    assert m["params"] == 0 and np.allclose(m["confidence_per_step"], 1 / 6, atol=1e-3)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(ValueError, match="no adversary checkpoint"):
        load_adversary(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="no bundled 'lstm'"):
        load_adversary("lstm")
    other = save_checkpoint(tmp_path / "policy.pt", kind="policy", config={}, state_dict={})
    with pytest.raises(CheckpointError, match="expected 'adversary'"):
        load_adversary(other)
    path = save_adversary(tmp_path / "a.pt", LSTMAdversary(n_agents=4))
    assert load_adversary(path).n_agents == 4


def test_datasets_from_a_controller(tmp_path):
    data = make_datasets("scripted_pd", train=12, test=6, seed=5, out_dir=tmp_path)
    assert data.train.n_episodes == 12 and data.test.n_episodes == 6
    assert not np.allclose(data.train.positions[:6, 0], data.test.positions[:, 0])  # different rollouts
    assert (tmp_path / "train.npz").is_file() and (tmp_path / "test.npz").is_file()
    assert len(set(data.train.leader.tolist())) > 1  # the leader sits in random slots


def test_cli_train_and_evaluate(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli_main(["adversary", "train", "--model", "scalable_lstm", "--controller", "scripted_pd", "--episodes", "20",
                     "--test-episodes", "5", "--epochs", "2", "--out", str(out), "--no-progress"]) == 0
    assert (out / "checkpoint.pt").is_file() and (out / "train.npz").is_file()
    capsys.readouterr()
    assert cli_main(["adversary", "evaluate", "--model", str(out / "checkpoint.pt"), "--controller", "scripted_pd",
                     "--episodes", "8", "--n-agents", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["params"] == 936 and result["n_agents"] == 4
    assert 0.0 <= result["accuracy"] <= 1.0 and len(result["accuracy_per_step"]) == 51


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert cli_main(["adversary", "evaluate", "--model", str(tmp_path / "nope.pt"), "--controller", "scripted_pd"]) == 2
    assert "no adversary checkpoint" in capsys.readouterr().err
    path = save_adversary(tmp_path / "lstm.pt", LSTMAdversary(n_agents=6))
    assert cli_main(["adversary", "evaluate", "--model", str(path), "--controller", "scripted_pd", "--episodes", "3",
                     "--n-agents", "4"]) == 2
    assert "built for n = 6" in capsys.readouterr().err


def test_bundled_scalable_lstm_loads_by_name():
    from training.adversary.networks import BUNDLED_ADVERSARY

    if not BUNDLED_ADVERSARY.is_file():
        pytest.skip("no bundled Scalable-LSTM in this checkout")
    model = load_adversary("scalable_lstm")
    assert isinstance(model, ScalableLSTM) and model.num_params() == 936 and not model.training
    assert model.metrics["controller"] == "naive"
    assert model(positions(2, 51, 3)).shape == (2, 51, 3)


@pytest.mark.parametrize("keep", ["val_loss", "val_accuracy", "last"])
def test_keep_chooses_which_epochs_weights_come_back(keep):
    train = synthetic_episodes(60, steps=5, seed=0)
    cfg = TrainConfig(model="scalable_lstm", epochs=6, patience=6, lr=1e-2, seed=0, keep=keep)
    result = train_adversary(train, cfg, progress=False)
    history = result.history
    expected = {"last": len(history) - 1,
                "val_loss": min(range(len(history)), key=lambda i: history[i]["losses/val"]),
                "val_accuracy": max(range(len(history)), key=lambda i: (history[i]["charts/val_accuracy"], -i))}[keep]
    assert result.metrics["kept_epoch"] == expected
    assert result.metrics["best_epoch"] == min(range(len(history)), key=lambda i: history[i]["losses/val"])


def test_an_unknown_keep_is_refused():
    with pytest.raises(ValueError, match="keep must be one of"):
        train_adversary(synthetic_episodes(10, steps=5, seed=0), TrainConfig(keep="best"), progress=False)
