"""The dataset commands (validate, labels, labels-picture, evaluate) and ``train --help`` need no torch."""

from __future__ import annotations


def test_dataset_commands_run_without_torch(run_without_torch, synthetic_dataset, tmp_path) -> None:
    data = tmp_path / "data"
    result = run_without_torch(f"""
        import shutil
        shutil.copytree({str(synthetic_dataset)!r}, {str(data)!r})
        from canonnav.training import evaluate, labels, labels_cli, picture, validate
        assert validate.main([{str(data)!r}]) == 0
        assert labels_cli.main([{str(data)!r}]) == 0
        assert picture.main([{str(data)!r}, "--shard", "platform0", "--index", "0",
                             "--out", {str(tmp_path / "labels.png")!r}]) == 0
        assert evaluate.main(["--data", {str(data)!r}, "--samples", "2", "--no-progress"]) == 0
        from canonnav.training.cli import build_parser  # the train parser; torch only once it runs
        args = build_parser().parse_args(["--data", "D", "--out", "R", "--ablate", "progress"])
        assert args.ablate == ["progress"]
        heavy = [m for m in ("torch", "transformers", "peft", "onnx", "safetensors") if m in sys.modules]
        assert not heavy, heavy
        print("OK")
        """)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().endswith("OK")
    assert (tmp_path / "labels.png").is_file()
