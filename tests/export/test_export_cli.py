"""``canonnav-export`` command line: user errors exit 2 with a message, before anything is written."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from canonnav.export.cli import main  # noqa: E402


@pytest.mark.parametrize("flag", ["--checkpoint", "--backbone-weights"])
def test_missing_weights_file_exits_2(tmp_path, capsys, flag):
    out = tmp_path / "model"
    code = main(["--config", "tiny", "--out", str(out), flag, str(tmp_path / "nope.pth")])
    assert code == 2
    assert "nope.pth" in capsys.readouterr().err
    assert not (out / "manifest.json").exists()


def test_bad_spacing_exits_2(tmp_path, capsys):
    code = main(["--config", "tiny", "--out", str(tmp_path / "m"), "--waypoint-spacing", "-0.3"])
    assert code == 2
    assert "waypoint_spacing_m" in capsys.readouterr().err


def test_checkpoint_of_another_config_exits_2(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    path = tmp_path / "wrong.pt"
    torch.save({"encoder.fuse.weight": torch.zeros(1)}, path)
    assert main(["--config", "tiny", "--out", str(tmp_path / "m"), "--checkpoint", str(path)]) == 2
    assert "wrong.pt" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".safetensors", ".pt"])
def test_checkpoint_round_trip(tmp_path, suffix):
    torch = pytest.importorskip("torch")
    from canonnav.export.model_dir import build_network

    net = build_network("tiny", seed=5)
    path = tmp_path / f"ckpt{suffix}"
    state = {k: v.contiguous() for k, v in net.state_dict().items()}
    if suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file(state, str(path))
    else:
        torch.save(state, path)
    loaded = build_network("tiny", seed=0, checkpoint=path)
    for key, value in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
