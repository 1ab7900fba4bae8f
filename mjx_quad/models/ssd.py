"""SSD (state-space duality) core of Mamba2, as pure functions over ONE sequence.

Per head h, with scalar decay per token (ngroups = 1, so B and C are shared by all heads):

    h_t = exp(dt_t A) h_{t-1} + dt_t x_t B_t^T        state (P, N)
    y_t = h_t C_t                                     output (P,)

The D skip connection belongs to the layer, not here. Three equivalent evaluations:
`ssd_scan` (parallel prefix scan), `ssd_chunked` (the matmul "dual" form of mamba_ssm's
`ssd_minimal.py`) and `ssd_step` (one token, for streaming). Batch with `jax.vmap`.

Shapes: x (L, H, P), dt (L, H) > 0 (already softplus-ed), A (H,) < 0, B (L, N), C (L, N),
state (H, P, N), reset (L,) bool. A reset at token t zeroes the state before token t is added.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _check_shapes(x: jax.Array, dt: jax.Array, A: jax.Array, B: jax.Array, C: jax.Array) -> None:
    if x.ndim != 3:
        raise ValueError(f"x must be (L, H, P); got shape {x.shape}")
    L, H, _ = x.shape
    if L < 1:
        raise ValueError(f"sequence length must be >= 1; got x shape {x.shape}")
    if dt.shape != (L, H):
        raise ValueError(f"dt must be (L, H) = {(L, H)}; got {dt.shape}")
    if A.shape != (H,):
        raise ValueError(f"A must be (H,) = {(H,)}; got {A.shape}")
    if B.ndim != 2 or B.shape[0] != L or C.shape != B.shape:
        raise ValueError(f"B and C must both be (L, N) with L = {L}; got B {B.shape}, C {C.shape}")


def _log_decay(dt: jax.Array, A: jax.Array, reset: jax.Array | None) -> jax.Array:
    """dt (L, H), A (H,), reset (L,) -> log decay dt*A (L, H), -inf at reset tokens (decay 0)."""
    log_decay = dt * A
    if reset is None:
        return log_decay
    return jnp.where(reset[:, None], -jnp.inf, log_decay)


def segsum(log_decay: jax.Array) -> jax.Array:
    """Segment sums of log-decays: (..., T) -> (..., T, T).

    out[..., i, j] = sum_{k=j+1}^{i} log_decay[..., k] for i >= j, and -inf above the diagonal so
    that exp() gives the causal decay matrix exactly 0 there (masking after exp would give 0*inf).
    Sums are built by a masked cumsum rather than as differences of one cumsum: differences lose
    fp32 precision and would be -inf - -inf = NaN across a reset.
    """
    T = log_decay.shape[-1]
    strictly_lower = jnp.tril(jnp.ones((T, T), dtype=bool), k=-1)
    repeated = jnp.where(strictly_lower, log_decay[..., :, None], 0.0)  # [i, j] = a_i for i > j
    sums = jnp.cumsum(repeated, axis=-2)
    # Sums of non-positive terms are non-positive in fp32 too; the clamp is a guard for callers
    # that pass a positive log-decay by mistake, so exp() can never overflow.
    sums = jnp.minimum(sums, 0.0)
    lower = jnp.tril(jnp.ones((T, T), dtype=bool), k=0)
    return jnp.where(lower, sums, -jnp.inf)


def ssd_scan(
    x: jax.Array,
    dt: jax.Array,
    A: jax.Array,
    B: jax.Array,
    C: jax.Array,
    initial_state: jax.Array | None = None,
    reset: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """SSD by `jax.lax.associative_scan` over (decay, state) pairs.

    Args: x (L, H, P), dt (L, H), A (H,), B (L, N), C (L, N), initial_state (H, P, N) or None
    (zeros), reset (L,) bool or None. Returns y (L, H, P) and the final state (H, P, N).
    Its backward pass keeps every per-token state (L, H, P, N); prefer `ssd_chunked` for training.
    """
    _check_shapes(x, dt, A, B, C)
    x, dt, A, B, C = (v.astype(jnp.float32) for v in (x, dt, A, B, C))
    decay = jnp.exp(_log_decay(dt, A, reset))  # (L, H)
    inputs = jnp.einsum("lhp,ln->lhpn", x * dt[..., None], B)  # (L, H, P, N)
    if initial_state is not None:
        # Folding h_0 into the first input keeps the scan itself start-from-zero.
        inputs = inputs.at[0].add(decay[0, :, None, None] * initial_state.astype(jnp.float32))

    def combine(left, right):
        decay_l, state_l = left
        decay_r, state_r = right
        return decay_l * decay_r, decay_r[..., None, None] * state_l + state_r

    _, states = jax.lax.associative_scan(combine, (decay, inputs))  # (L, H, P, N)
    y = jnp.einsum("lhpn,ln->lhp", states, C)
    return y, states[-1]


def ssd_chunked(
    x: jax.Array,
    dt: jax.Array,
    A: jax.Array,
    B: jax.Array,
    C: jax.Array,
    chunk_size: int,
    initial_state: jax.Array | None = None,
    reset: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """SSD in its chunked matmul (state-space dual) form, as mamba_ssm's `ssd_minimal_discrete`.

    Args: x (L, H, P), dt (L, H), A (H,), B (L, N), C (L, N), chunk_size (L is padded to a
    multiple of it; a sequence shorter than it is one chunk of L tokens), initial_state (H, P, N)
    or None (zeros), reset (L,) bool or None.
    Returns y (L, H, P) and the final state (H, P, N). Cost O(L * chunk_size) time and memory.
    """
    _check_shapes(x, dt, A, B, C)
    if not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive int; got {chunk_size!r}")
    L, H, P = x.shape
    N = B.shape[-1]
    x, dt, A, B, C = (v.astype(jnp.float32) for v in (x, dt, A, B, C))
    chunk_size = min(chunk_size, L)  # padding a short sequence to a whole chunk only wastes work

    # Padded tokens have dt = 0 and x = 0: decay 1 and no input, so the final state is unchanged.
    pad = (-L) % chunk_size
    num_chunks = (L + pad) // chunk_size
    x_dt = jnp.pad(x * dt[..., None], ((0, pad), (0, 0), (0, 0)))
    log_decay = jnp.pad(_log_decay(dt, A, reset), ((0, pad), (0, 0)))
    B, C = (jnp.pad(v, ((0, pad), (0, 0))) for v in (B, C))

    x_dt = x_dt.reshape(num_chunks, chunk_size, H, P)  # (c, l, H, P)
    B, C = (v.reshape(num_chunks, chunk_size, N) for v in (B, C))  # (c, l, N)
    log_decay = log_decay.reshape(num_chunks, chunk_size, H).transpose(2, 0, 1)  # (H, c, l)
    decay_from_start = jnp.cumsum(log_decay, axis=-1)  # (H, c, l): log prod_{k<=l} a_k in chunk
    intra = segsum(log_decay)  # (H, c, l, s)
    f32 = jnp.float32

    # Contractions are written pairwise so no (l, s, H, P)-sized intermediate is ever formed.
    # 1. Within-chunk outputs: masked "attention" (C_l . B_s) * decay(l <- s) applied to x.
    scores = jnp.einsum("cln,csn->cls", C, B, preferred_element_type=f32)
    y_diag = jnp.einsum("hcls,cshp->clhp", scores * jnp.exp(intra), x_dt, preferred_element_type=f32)
    # 2. State of each chunk at its end, from its own tokens only (last row of the segsums).
    decay_to_end = jnp.exp(intra[..., -1, :]).transpose(1, 2, 0)  # (c, l, H)
    chunk_states = jnp.einsum("cln,clhp->chpn", B, x_dt * decay_to_end[..., None], preferred_element_type=f32)
    if num_chunks == 1 and initial_state is None:
        # One chunk from a zero state (the policy's 17-token sequences): no state enters the chunk,
        # so steps 3-4 would only add zeros; the chunk's own end state is the final state.
        return y_diag.reshape(chunk_size, H, P)[:L], chunk_states[0]
    # 3. Pass states between chunks: a recurrence over c + 1 boundaries, itself a small segsum.
    if initial_state is None:
        initial_state = jnp.zeros((H, P, N), f32)
    chunk_states = jnp.concatenate([initial_state.astype(f32)[None], chunk_states], axis=0)
    chunk_log_decay = jnp.pad(decay_from_start[..., -1], ((0, 0), (1, 0)))  # (H, c + 1)
    between = jnp.exp(segsum(chunk_log_decay))  # (H, c + 1, c + 1)
    states = jnp.einsum("hzc,chpn->zhpn", between, chunk_states, preferred_element_type=f32)
    states_in, final_state = states[:-1], states[-1]  # state entering each chunk; after the last
    # 4. Contribution of the state entering each chunk to that chunk's outputs.
    decay_from_chunk_start = jnp.exp(decay_from_start).transpose(1, 2, 0)[..., None]  # (c, l, H, 1)
    y_off = jnp.einsum("cln,chpn->clhp", C, states_in, preferred_element_type=f32) * decay_from_chunk_start
    y = (y_diag + y_off).reshape(num_chunks * chunk_size, H, P)[:L]
    return y, final_state


def ssd_step(
    state: jax.Array,
    x: jax.Array,
    dt: jax.Array,
    A: jax.Array,
    B: jax.Array,
    C: jax.Array,
    reset: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """One token of the recurrence.

    Args: state (H, P, N), x (H, P), dt (H,), A (H,), B (N,), C (N,), reset () bool or None.
    Returns y (H, P) and the new state (H, P, N).
    """
    if state.ndim != 3 or x.shape != state.shape[:2] or dt.shape != state.shape[:1]:
        raise ValueError(
            f"expected state (H, P, N), x (H, P), dt (H,); got {state.shape}, {x.shape}, {dt.shape}"
        )
    if A.shape != dt.shape or B.shape != state.shape[2:] or C.shape != B.shape:
        raise ValueError(
            f"expected A (H,), B (N,), C (N,) for state {state.shape}; got {A.shape}, {B.shape}, {C.shape}"
        )
    decay = jnp.exp(dt * A)
    if reset is not None:
        decay = jnp.where(reset, 0.0, decay)
    state = decay[:, None, None] * state + jnp.einsum("hp,n->hpn", x * dt[:, None], B)
    return jnp.einsum("hpn,n->hp", state, C), state
