"""A GR00T N1.7 policy saved by lerobot's own ``save_pretrained`` (no ``fp2/``): where its architecture is.

lerobot 0.6.1 writes ``config.json`` (``GrootConfig``: features, ``chunk_size``, ``max_state_dim``/
``max_action_dim``, ``embodiment_tag``, ``base_model_path``) and ``model.safetensors`` (every tensor of the
policy, the LLM already cut to ``select_layer`` layers). The architecture is not in either: lerobot rebuilds
it from ``base_model_path`` (the base model's ``config.json``, a ``GR00TN17Config`` naming its backbone
``model_name``) and the backbone's Qwen3-VL config (lerobot's hard-coded copy for Cosmos-Reason2-2B,
``AutoConfig`` otherwise). The tensor shapes fix most sizes but not the attention head counts of the vision
tower, the DiT and the VL self-attention (fused or ``heads × head_dim`` projections), the M-RoPE sections,
nor which vision blocks feed the deepstack mergers, so FP2 reads the architecture where lerobot does, offline:

- ``base_model_path`` a local directory with ``config.json`` → that config (its N1.7 keys);
- ``base_model_path`` lerobot's default ``nvidia/GR00T-N1.7-3B`` → lerobot's N1.7 defaults, which mirror
  that checkpoint's config;
- the backbone: lerobot's Cosmos-Reason2-2B copy for that name, else a local directory's ``config.json``.

The strict weight load then checks every tensor's name and shape against the model built from it. The
backend config comes from lerobot's: cameras and image size from the features, ``chunk_length`` from
``chunk_size``, ``embodiment_id`` from the tag; the tokenizer from ``<checkpoint>/tokenizer/``, else the
backbone directory (where lerobot's processor reads it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fp2.checkpoint import CheckpointError

TOKENIZER_DIR = "tokenizer"


def _config_dir(path: str | None) -> Path | None:
    if path is None:
        return None
    p = Path(path).expanduser()
    return p if (p / "config.json").is_file() else None


def lerobot_architecture(directory: Path, lerobot_config: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(GR00TN17Config kwargs, Qwen3VLConfig kwargs)`` of the GR00T policy lerobot saved in
    ``directory``."""
    from lerobot.policies.groot import groot_n1_7
    from lerobot.policies.groot.configuration_groot import GROOT_N1_7_BASE_MODEL
    from transformers import AutoConfig

    base = lerobot_config.base_model_path
    where = f"GR00T checkpoint {directory} (saved by lerobot, no fp2/)"
    base_dir = _config_dir(base)
    if base_dir is not None:
        saved = groot_n1_7.GR00TN17Config.from_pretrained(str(base_dir), local_files_only=True).to_dict()
        model = {k: saved[k] for k in groot_n1_7.GR00T_N1_7_DEFAULTS if k in saved}
    elif base == GROOT_N1_7_BASE_MODEL:
        model = {}  # lerobot's GR00TN17Config defaults are this checkpoint's config
    else:
        raise CheckpointError(
            f"{where}: the architecture is not saved with the weights; lerobot reads it from base_model_path "
            f"{base!r}, which is not a local directory with config.json (FP2 never downloads): point "
            "config.json's base_model_path at the base model's directory"
        )
    model = {**groot_n1_7.GR00T_N1_7_DEFAULTS, **model}
    name = str(model["model_name"])
    if groot_n1_7._is_cosmos_reason2_backbone(name):
        backbone = groot_n1_7._cosmos_reason2_qwen3_vl_config().to_dict()
    elif (backbone_dir := _config_dir(name)) is not None:
        backbone = AutoConfig.from_pretrained(str(backbone_dir), local_files_only=True).to_dict()
    else:
        raise CheckpointError(
            f"{where}: its base model's backbone model_name {name!r} is not a local directory with "
            "config.json (FP2 never downloads)"
        )
    # lerobot's config, not the base's, fixes what was trained: the padded state/action widths.
    model["max_state_dim"] = int(lerobot_config.max_state_dim)
    model["max_action_dim"] = int(lerobot_config.max_action_dim)
    return model, backbone


def lerobot_backend_values(directory: Path, lerobot_config: Any) -> dict[str, Any]:
    """:class:`~fp2_adapters.groot.config.GrootBackendConfig` fields that lerobot's ``config.json`` fixes."""
    from lerobot.policies.groot.processor_groot import N1_7_EMBODIMENT_MAPPING

    prefix = "observation.images."
    cams = {
        k[len(prefix) :]: tuple(f.shape)
        for k, f in lerobot_config.input_features.items()
        if k.startswith(prefix)
    }
    sizes = {shape[-2:] for shape in cams.values()}
    if not cams or len(sizes) != 1 or len({*next(iter(sizes))}) != 1:
        raise CheckpointError(
            f"GR00T checkpoint {directory}: config.json input_features: expected {prefix}<camera> features "
            f"of one square size, got {cams}"
        )
    tag = lerobot_config.embodiment_tag
    if tag not in N1_7_EMBODIMENT_MAPPING:
        raise CheckpointError(
            f"GR00T checkpoint {directory}: embodiment_tag {tag!r}: expected one of "
            f"{sorted(N1_7_EMBODIMENT_MAPPING)}"
        )
    return {
        "cameras": tuple(cams),
        "image_size": int(next(iter(sizes))[0]),
        "chunk_length": int(lerobot_config.chunk_size),
        "embodiment_id": int(N1_7_EMBODIMENT_MAPPING[tag]),
    }


def lerobot_tokenizer(directory: Path, model_config: dict[str, Any]) -> Any:
    """The Qwen3-VL tokenizer: ``<directory>/tokenizer/``, else the backbone's local directory."""
    from transformers import AutoTokenizer

    backbone = model_config.get("model_name")  # FP2's own checkpoints keep the tokenizer beside the weights
    candidates = [directory / TOKENIZER_DIR] + ([Path(str(backbone)).expanduser()] if backbone else [])
    for candidate in candidates:
        if (candidate / "tokenizer_config.json").is_file():
            return AutoTokenizer.from_pretrained(str(candidate), local_files_only=True)
    raise CheckpointError(
        f"GR00T checkpoint {directory}: no tokenizer: expected {directory / TOKENIZER_DIR}/"
        + (f" or one in the backbone directory {backbone!r}" if backbone else "")
        + " (FP2 never downloads)"
    )
