"""The GPU check (``scripts/gpu_check.sh``, :mod:`fp2.bench.gpu_check`) on the CPU at tiny size.

Pins down: the report's keys and that ``overhead_vs_backend`` is ψ+π_F / chunk, the time box (a backend
not started or cut after its build is ``skipped`` with a reason, and the JSON is still complete), an error
in one backend recorded without losing the report, the script's one-line refusal without CUDA and its
``$OUT`` path, and the full-size GR00T configuration building offline (on the meta device).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
import torch

from fp2.bench import gpu_check
from fp2.bench.gpu_check import BACKENDS, GpuCheckConfig, run_gpu_check

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "gpu_check.sh"
FAST = {"chunk_iters": 2, "chunk_warmup": 1, "step_iters": 3, "step_warmup": 1}
HEADER_KEYS = {"kind", "device", "device_name", "torch", "cuda", "config", "backends", "elapsed_s"}
MEASURED_KEYS = {
    "status",
    "build_s",
    "params",
    "param_dtypes",
    "dtype",
    "setup",
    "first_chunk_ms",
    "token_shape",
    "chunk_ms",
    "chunk_p99_ms",
    "psi_pif_ms",
    "psi_pif_p99_ms",
    "overhead_vs_backend",
    "peak_memory_bytes",
}


def _tiny(**overrides: object) -> GpuCheckConfig:
    return GpuCheckConfig(device="cpu", tiny=True, **{**FAST, **overrides})  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def measured(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("gpu_check") / "report.json"
    return run_gpu_check(_tiny(), out), out


def test_tiny_run_reports_every_backend_with_overhead_as_ratio(measured: tuple[dict, Path]) -> None:
    report, out = measured
    assert json.loads(out.read_text()) == report
    assert set(report) >= HEADER_KEYS and report["kind"] == "fp2.gpu_check"
    assert report["device"] == "cpu" and report["torch"] == torch.__version__
    assert list(report["backends"]) == list(BACKENDS)
    for name, entry in report["backends"].items():
        assert set(entry) == MEASURED_KEYS, name
        assert entry["status"] == "measured"
        assert entry["chunk_ms"] > 0 and entry["psi_pif_ms"] > 0 and entry["params"] > 0
        ratio = entry["psi_pif_ms"] / entry["chunk_ms"]
        assert entry["overhead_vs_backend"] == pytest.approx(ratio, rel=1e-3)
        batch, tokens, width = entry["token_shape"]
        assert batch == 1 and tokens > 0 and width > 0
        assert sum(entry["param_dtypes"].values()) == entry["params"]
        assert entry["peak_memory_bytes"] is None  # CPU: no device memory counter
        assert report["overhead_vs_backend"][name] == entry["overhead_vs_backend"]
        assert report["backend_chunk_ms"][name] == entry["chunk_ms"]
        assert report["psi_pif_ms"][name] == entry["psi_pif_ms"]


def test_zero_deadline_skips_every_backend_and_still_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    report = run_gpu_check(_tiny(deadline_s=0.0), out)
    assert json.loads(out.read_text()) == report
    for entry in report["backends"].values():
        assert entry["status"] == "skipped" and "deadline" in entry["reason"]
    assert report["overhead_vs_backend"] == {}


def test_deadline_passed_during_a_build_skips_its_timing_and_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    now = [0.0]
    real = gpu_check.BUILDERS["pi05"]

    def slow_build(device: str, tiny: bool, seed: int) -> tuple:
        built = real(device, tiny, seed)
        now[0] += 1000.0  # the build "took" 1000 s
        return built

    monkeypatch.setitem(gpu_check.BUILDERS, "pi05", slow_build)
    config = _tiny(deadline_s=10.0, start_margin_s=0.0)
    report = run_gpu_check(config, tmp_path / "r.json", clock=lambda: now[0])
    pi05, groot = report["backends"]["pi05"], report["backends"]["groot"]
    assert pi05["status"] == "skipped" and "after building" in pi05["reason"]
    assert pi05["build_s"] == 1000.0 and len(pi05["token_shape"]) == 3 and "chunk_ms" not in pi05
    assert pi05["first_chunk_ms"] == 0.0  # the fake clock stood still
    assert groot["status"] == "skipped" and "deadline" in groot["reason"]
    assert json.loads((tmp_path / "r.json").read_text()) == report


def test_a_failing_backend_is_recorded_and_the_report_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(device: str, tiny: bool, seed: int) -> tuple:
        raise RuntimeError("out of memory\nsecond line")

    monkeypatch.setitem(gpu_check.BUILDERS, "groot", broken)
    report = run_gpu_check(_tiny(backends=("groot",)), tmp_path / "r.json")
    assert report["backends"]["groot"]["status"] == "error"
    assert report["backends"]["groot"]["reason"] == "RuntimeError: out of memory"
    assert json.loads((tmp_path / "r.json").read_text()) == report


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="backends"):
        GpuCheckConfig(backends=("pi0",))
    with pytest.raises(gpu_check.DeviceUnavailable, match="--tiny"):
        gpu_check.check_device(GpuCheckConfig(device="cpu"))


def _script(*args: str, out_dir: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "OUT"}
    if out_dir is not None:
        env["OUT"] = str(out_dir)
    return subprocess.run(
        ["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=120, cwd=ROOT
    )


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
def test_script_refuses_in_one_line_without_cuda(tmp_path: Path) -> None:
    result = _script(str(tmp_path / "r.json"))
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "no CUDA device" in lines[0] and "--device cpu --tiny" in lines[0]
    assert not (tmp_path / "r.json").exists()


def test_script_writes_to_out_on_cpu_tiny(tmp_path: Path) -> None:
    result = _script("--device", "cpu", "--tiny", "--deadline-s", "0", out_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["config"]["tiny"] is True and set(report["backends"]) == set(BACKENDS)
    assert all(e["status"] == "skipped" for e in report["backends"].values())


def test_full_size_groot_builds_offline_with_lerobots_n17_config() -> None:
    """The real N1.7 (3.14 B parameters, 188 tokens of width 2048 for two 256² cameras), built on the
    meta device: no weights are allocated and nothing is downloaded."""
    from fp2_adapters.groot.full_size import build_full_size

    backend = build_full_size("meta")
    assert sum(p.numel() for p in backend.module.parameters()) == 3_144_016_000
    assert (backend.num_tokens, backend.token_dim) == (188, 2048)
    assert backend.policy.config.use_bf16
    assert len(backend.policy._groot_model.backbone.language_model.layers) == 16  # select_layer


def test_full_size_pi05_builds_offline_with_lerobots_default_config(monkeypatch: pytest.MonkeyPatch) -> None:
    """The real π0.5 (4.14 B parameters, bfloat16 but for SigLIP and the norms; 968 tokens of width 2048 for
    three 224² cameras + 200 prompt tokens) with the stand-in tokenizer, built on the meta device."""
    from lerobot.policies.pi05.modeling_pi05 import PI05Pytorch

    from fp2_adapters.pi import lerobot_checkpoint as ckpt
    from fp2_adapters.pi.full_size import build_full_size

    real = ckpt.build_policy

    def on_meta(variant: str, config: object, tiny: object) -> object:
        with torch.device("meta"):
            return real(variant, config, tiny)

    monkeypatch.setattr(ckpt, "build_policy", on_meta)
    monkeypatch.setattr(PI05Pytorch, "to", lambda self, *a, **k: self)  # lerobot's move to config.device
    backend = build_full_size("pi05", "cpu")
    params = list(backend.module.parameters())
    assert sum(p.numel() for p in params) == 4_143_404_816
    assert sum(p.numel() for p in params if p.dtype == torch.bfloat16) == 3_609_853_952
    assert (backend.num_tokens, backend.token_dim) == (968, 2048)
    assert backend.policy.config.chunk_size == 50 and backend.policy.config.num_inference_steps == 10


def test_script_refuses_to_replace_a_report_it_did_not_write(tmp_path: Path) -> None:
    (tmp_path / "gpu_check.json").write_text("{}\n")
    result = _script("--device", "cpu", "--tiny", "--deadline-s", "0", out_dir=tmp_path)
    assert result.returncode == 2
    assert "already exists" in result.stderr and "--overwrite" in result.stderr
    assert (tmp_path / "gpu_check.json").read_text() == "{}\n"
    again = _script("--device", "cpu", "--tiny", "--deadline-s", "0", "--overwrite", out_dir=tmp_path)
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "gpu_check.json").read_text())["config"]["tiny"] is True
