"""The context compressor ψ: one learnable query cross-attends to the RFM's contextual tokens.

``naive_forward`` is the textbook computation: LayerNorm every raw token, project it ``D → d``, then run
``num_blocks`` pre-norm blocks (multi-head cross-attention of the query to the projected tokens + MLP,
both residual). It costs ``O(S·D·d)``, dominated by projecting all ``S`` tokens.

``forward`` computes the same function in ``O(S·D·H)`` (``H`` heads). Because only one query attends,
every linear map on the token side can be moved onto the query side:

* scores: ``q_h·W_k,h (W_p x_s + b_p) = (W_pᵀ W_k,hᵀ q_h)·x_s + const_h``; a per-head constant
  does not change a softmax, so it is dropped exactly;
* LayerNorm: ``x_s = γ ⊙ (c_s − μ_s)/σ_s + β``, so ``u·x_s = ((γ⊙u)·c_s − μ_s Σ(γ⊙u))/σ_s + const``;
  only the per-token mean and std of the raw tokens are needed, never the normalised tokens;
* values: ``Σ_s a_s (W_v,h (W_p x_s + b_p) + b_v,h) = W_v,h (W_p (Σ_s a_s x_s) + b_p) + b_v,h`` since
  ``Σ_s a_s = 1``, and ``Σ_s a_s x_s = γ ⊙ (Σ_s (a_s/σ_s) c_s − Σ_s a_s μ_s/σ_s) + β``.

Per block this needs the raw tokens twice, as ``(H, D) @ Cᵀ`` (scores) and ``(H, S) @ C`` (values) —
the fast layouts of these products on CPU (``C @ U`` is ~3× slower); the first block's product also
yields the token sums (a row of ones), and one more pass gives ``Σ c²`` for the variance. No normalised
or centred copy of the tokens is ever made. Under ``torch.no_grad``/``inference_mode`` the
parameter-only products (block 0's folded keys, each block's ``(H, e, D)`` key and value maps through
``W_p``) are cached and rebuilt when a parameter changes, and for float32 CPU tokens each block's scores,
softmax and values run as one numba pass that reads the tokens once (a running softmax over tiles,
:mod:`fp2.compressor.kernels`; the first block's pass also yields the token statistics; ``FP2_NUMBA=0``
keeps torch's products); training multiplies right to left instead.
The folded sums cancel in float32 when a token's mean dwarfs its spread (``μ² > 4σ²``, rare in hidden
states, which are roughly zero-centred per token); such a batch is computed by the naive path instead.
Both paths share the same parameters and agree to float rounding; tests pin that down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import torch
from torch import Tensor, nn

from fp2.compressor.config import CompressorConfig

# Fold only while every valid token has μ² ≤ 4 (σ² + eps): float32 cancellation then stays ~1e-6.
_CANCELLATION_RATIO = 4.0


class CrossAttentionBlock(nn.Module):
    """Pre-norm (query side only) multi-head cross-attention + MLP, each with a residual."""

    def __init__(self, cfg: CompressorConfig) -> None:
        super().__init__()
        d = cfg.latent_dim
        self.num_heads = cfg.num_heads
        self.head_dim = cfg.head_dim
        self.query_norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d, bias=False)  # a key bias only shifts every score equally: no effect
        self.v = nn.Linear(d, d)
        self.out = nn.Linear(d, d)
        self.mlp_norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.mlp = nn.Sequential(nn.Linear(d, cfg.mlp_dim), nn.GELU(), nn.Linear(cfg.mlp_dim, d))

    def head_queries(self, q: Tensor) -> Tensor:
        """``(B, d)`` query → ``(B, H, head_dim)`` per-head queries, already scaled by ``1/√head_dim``."""
        qh = self.q(self.query_norm(q)).view(q.shape[0], self.num_heads, self.head_dim)
        return qh * (1.0 / math.sqrt(self.head_dim))

    def finish(self, q: Tensor, heads: Tensor) -> Tensor:
        """Residual update of ``q (B, d)`` from the attended values ``heads (B, H, head_dim)``."""
        q = q + self.out(heads.reshape(q.shape[0], -1))
        return q + self.mlp(self.mlp_norm(q))


def _stamp(params: tuple[nn.Parameter, ...]) -> tuple[tuple[int, int], ...]:
    """What changes when a parameter is written in place (version) or moved (data pointer)."""
    return tuple((p.data_ptr(), p._version) for p in params)


def _use_kernels(tokens: Tensor) -> ModuleType | None:
    """:mod:`fp2.compressor.kernels` for float32 CPU tokens when Numba is on (``FP2_NUMBA``), else None."""
    from fp2.control import using_numba

    if tokens.dtype != torch.float32 or tokens.device.type != "cpu" or not using_numba():
        return None
    from fp2.compressor import kernels

    return kernels


def _drop_folds(module: ContextCompressor, _incompatible_keys: object) -> None:
    module._folds = None


@dataclass(frozen=True)
class _InferenceFolds:
    """ψ's parameter-only products for inference: each block's weights folded onto the raw tokens.

    Per block ``(H, e, D)`` key and value maps (``γ ⊙`` rows of ``W_k,h W_p`` and ``W_v,h W_p diag γ``) turn
    the per-call folds into one small batched product each, instead of two through ``W_p``.
    """

    params: tuple[nn.Parameter, ...]  # the parameters they were built from
    stamp: tuple[tuple[int, int], ...]  # (data_ptr, version) of each, at build time
    first_rows: Tensor  # (H + 1, D): block 0's folded keys and a row of ones
    keys: tuple[Tensor, ...]  # per block (H, e, D)
    values: tuple[Tensor, ...]  # per block (H, e, D)
    value_bias: tuple[Tensor, ...]  # per block (H, e): W_v,h (W_p β + b_p) + b_v,h

    @staticmethod
    def build(
        psi: ContextCompressor, params: tuple[nn.Parameter, ...], stamp: tuple[tuple[int, int], ...]
    ) -> _InferenceFolds:
        w_p, norm = psi.proj.weight, psi.token_norm
        w_scaled = w_p * norm.weight  # (d, D) = W_p diag γ
        proj_beta = w_p @ norm.bias + psi.proj.bias  # (d,)
        keys, values, biases = [], [], []
        for blk in psi.blocks:
            h, e = blk.num_heads, blk.head_dim
            keys.append((blk.k.weight @ w_scaled).view(h, e, -1))
            values.append((blk.v.weight @ w_scaled).view(h, e, -1))
            biases.append((blk.v.weight @ proj_beta + blk.v.bias).view(h, e))
        return _InferenceFolds(params, stamp, psi._first_rows(), tuple(keys), tuple(values), tuple(biases))


class ContextCompressor(nn.Module):
    """ψ: ``tokens (B, S, D)`` float + ``mask (B, S)`` bool (True = valid) → ``z (B, d)``.

    Padded tokens get zero attention weight, so their (finite) values never affect ``z``. A sample with
    no valid token is an error, not a NaN.
    """

    def __init__(self, cfg: CompressorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.token_norm = nn.LayerNorm(cfg.token_dim, eps=cfg.ln_eps)
        self.proj = nn.Linear(cfg.token_dim, cfg.latent_dim)
        self.query = nn.Parameter(torch.randn(1, cfg.latent_dim) * cfg.query_init_std)
        self.blocks = nn.ModuleList(CrossAttentionBlock(cfg) for _ in range(cfg.num_blocks))
        self.final_norm = nn.LayerNorm(cfg.latent_dim, eps=cfg.ln_eps) if cfg.final_norm else nn.Identity()
        self._folds: _InferenceFolds | None = None
        self.register_load_state_dict_post_hook(_drop_folds)

    def _check(self, tokens: Tensor, mask: Tensor) -> Tensor:
        if tokens.dim() != 3 or tokens.shape[-1] != self.cfg.token_dim:
            raise ValueError(
                f"tokens: expected shape (B, S, {self.cfg.token_dim}), got {tuple(tokens.shape)}"
            )
        if not tokens.is_floating_point():
            raise ValueError(f"tokens: expected a floating-point tensor, got {tokens.dtype}")
        if mask.dtype != torch.bool or tuple(mask.shape) != tuple(tokens.shape[:2]):
            raise ValueError(
                f"mask: expected a bool tensor of shape {tuple(tokens.shape[:2])} (True = valid token), "
                f"got {mask.dtype} {tuple(mask.shape)}"
            )
        empty = ~mask.any(dim=1)
        if bool(empty.any()):
            rows = empty.nonzero().flatten().tolist()
            raise ValueError(f"mask: sample(s) {rows[:8]} have no valid token; ψ needs one per sample")
        return tokens.to(self.query.dtype)

    def naive_forward(self, tokens: Tensor, mask: Tensor) -> Tensor:
        """Reference path: project all ``S`` tokens to ``d``, then standard masked attention. ``O(S·D·d)``."""
        return self._naive(self._check(tokens, mask), mask)

    def _naive(self, tokens: Tensor, mask: Tensor) -> Tensor:
        b, s, _ = tokens.shape
        p = self.proj(self.token_norm(tokens))  # (B, S, d)
        q = self.query.expand(b, -1)
        pad = ~mask[:, None, :]  # (B, 1, S)
        for blk in self.blocks:
            h, e = blk.num_heads, blk.head_dim
            qh = blk.head_queries(q)  # (B, H, e)
            k = blk.k(p).view(b, s, h, e).transpose(1, 2)  # (B, H, S, e)
            v = blk.v(p).view(b, s, h, e).transpose(1, 2)
            scores = (k @ qh.unsqueeze(-1)).squeeze(-1).masked_fill(pad, float("-inf"))  # (B, H, S)
            attn = scores.softmax(dim=-1)
            q = blk.finish(q, (attn.unsqueeze(2) @ v).squeeze(2))
        return self.final_norm(q)

    def forward(self, tokens: Tensor, mask: Tensor) -> Tensor:
        """Folded path (see module docstring): same ``z`` as :meth:`naive_forward` in ``O(S·D·H)``."""
        tokens = self._check(tokens, mask)
        folds = None if torch.is_grad_enabled() else self._inference_folds()
        kernels = _use_kernels(tokens) if folds is not None else None
        if kernels is not None:
            return self._forward_kernels(tokens, mask, folds, kernels)
        h, dim = self.cfg.num_heads, tokens.shape[-1]
        # The first block's query is the learned one, shared by the batch, so its fold is (H, D); its pass
        # over the tokens also yields the token sums (a row of ones below it).
        first = folds.first_rows if folds is not None else self._first_rows()
        cols = tokens.transpose(1, 2)  # (B, D, S): the products as (H, D) @ Cᵀ, the fast layout
        raw_and_sum = torch.matmul(first, cols)  # (B, H + 1, S): pass 1 over the tokens
        raw, sums = raw_and_sum[:, :h], raw_and_sum[:, h : h + 1]
        sq = torch.linalg.vector_norm(tokens, dim=-1).square().unsqueeze(1)  # Σ c²: one more pass
        stats = self._token_stats(sums / dim, sq / dim, mask)
        if stats is None:
            return self._naive(tokens, mask)
        mean, rstd, pad = stats  # (B, 1, S) each
        # Scores of the raw tokens, LayerNorm folded in: (g·c_s − μ_s Σg) / σ_s.
        scores = (raw - first[:h].sum(-1, keepdim=True) * mean) * rstd
        q = self.query.expand(tokens.shape[0], -1)
        for i, blk in enumerate(self.blocks):
            if i > 0:
                g = self._fold_keys(i, q, folds)  # (B, H, D); pass 1 over the tokens, the mean term fused in
                scores = torch.baddbmm(-g.sum(-1, keepdim=True) * mean, g, cols) * rstd
            attn_r = scores.masked_fill(pad, float("-inf")).softmax(dim=-1) * rstd  # (B, H, S): a_s / σ_s
            mean_term = (attn_r * mean).sum(-1, keepdim=True)
            pooled = torch.baddbmm(-mean_term, attn_r, tokens)  # pass 2: Σ_s (a_s/σ_s)(c_s − μ_s)
            q = blk.finish(q, self._fold_values(i, pooled, folds))
        return self.final_norm(q)

    def _forward_kernels(
        self, tokens: Tensor, mask: Tensor, folds: _InferenceFolds, kernels: ModuleType
    ) -> Tensor:
        """Inference on float32 CPU tokens: one fused numba pass over the tokens per block
        (:func:`fp2.compressor.kernels.attend`), the first also computing the token statistics."""
        first = kernels.attend(folds.first_rows[: self.cfg.num_heads], tokens, mask, self.cfg.ln_eps, None)
        if first is None:
            return self._naive(tokens, mask)
        pooled, stats = first
        q = self.query.expand(tokens.shape[0], -1)
        for i, blk in enumerate(self.blocks):
            if i > 0:
                pooled = kernels.attend(self._fold_keys(i, q, folds), tokens, mask, self.cfg.ln_eps, stats)[0]
            q = blk.finish(q, self._fold_values(i, pooled, folds))
        return self.final_norm(q)

    def _first_rows(self) -> Tensor:
        """Block 0's folded keys ``(H, D)`` with a row of ones below: ``(H + 1, D)``."""
        g = self._fold_keys(0, self.query, None)[0]
        return torch.cat([g, g.new_ones(1, g.shape[-1])])

    def _fold_keys(self, i: int, q: Tensor, folds: _InferenceFolds | None) -> Tensor:
        """``g_h = γ ⊙ (W_pᵀ W_k,hᵀ q_h)`` for block ``i``'s query ``q (B, d)`` → ``(B, H, D)``."""
        blk = self.blocks[i]
        qh = blk.head_queries(q)  # (B, H, e)
        if folds is not None:
            return torch.bmm(qh.transpose(0, 1), folds.keys[i]).transpose(0, 1)  # (H, B, e) @ (H, e, D)
        # Training: multiply right to left, never forming the (d, D) product of the weights.
        h, e = blk.num_heads, blk.head_dim
        r = (qh.unsqueeze(2) @ blk.k.weight.view(h, e, h * e)).squeeze(2)  # (B, H, d)
        return (r @ self.proj.weight) * self.token_norm.weight

    def _fold_values(self, i: int, centred: Tensor, folds: _InferenceFolds | None) -> Tensor:
        """Block ``i``'s attended values ``(B, H, e)`` from ``Σ_s (a_s/σ_s)(c_s − μ_s)`` ``(B, H, D)``."""
        if folds is not None:
            heads = torch.bmm(folds.values[i], centred.permute(1, 2, 0))  # (H, e, D) @ (H, D, B)
            return heads.permute(2, 0, 1) + folds.value_bias[i]
        blk = self.blocks[i]
        h, e = blk.num_heads, blk.head_dim
        x_bar = centred * self.token_norm.weight + self.token_norm.bias  # Σ_s a_s LN(c_s)
        p_bar = self.proj(x_bar)  # (B, H, d) = Σ_s a_s Proj(LN(c_s))
        heads = (p_bar.unsqueeze(2) @ blk.v.weight.view(h, e, h * e).transpose(1, 2)).squeeze(2)
        return heads + blk.v.bias.view(h, e)

    def _inference_folds(self) -> _InferenceFolds | None:
        """The parameter-only products, recomputed when a parameter changed in place or was moved.

        Parameter objects replaced wholesale (``load_state_dict(assign=True)``) drop the cache through a
        load hook. ``None`` for parameters made under ``torch.inference_mode`` (no version counter).
        """
        folds = self._folds
        try:
            if folds is not None and folds.stamp == _stamp(folds.params):
                return folds
            params = tuple(self.parameters())
            self._folds = _InferenceFolds.build(self, params, _stamp(params))
        except RuntimeError:  # "Inference tensors do not track version counter"
            return None
        return self._folds

    def _token_stats(
        self, mean: Tensor, mean_sq_tokens: Tensor, mask: Tensor
    ) -> tuple[Tensor, Tensor, Tensor] | None:
        """Per-token mean, ``1/σ`` and padding ``(B, 1, S)`` from ``E[c]`` and ``E[c²]`` ``(B, 1, S)``;
        ``None`` where folding is not numerically safe.

        With ``μ² ≫ σ²`` both ``E[c²] − μ²`` and the folded scores ``(g·c − μ Σg)/σ`` cancel in float32.
        (``torch.var`` is a slow Welford loop on CPU, ~10× this whole pass, so it is not used.)
        """
        mean_sq = mean.square()
        var = (mean_sq_tokens - mean_sq).clamp_min(0.0) + self.cfg.ln_eps
        pad = ~mask.unsqueeze(1)
        if bool(((mean_sq > _CANCELLATION_RATIO * var) & ~pad).any()):
            return None
        # Zero stats on padding: an overflowing pad row (inf/NaN stats) then still gets weight exactly 0.
        return mean.masked_fill(pad, 0.0), torch.rsqrt(var).masked_fill(pad, 0.0), pad
