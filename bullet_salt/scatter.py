"""Per-impact scatter of the restitution coefficient (``Particle.restitution_spread``).

Law. Impact i of a particle uses e_i = clip(e (1 + s z_i), 0, 1), z_i standard normal, e the
particle's restitution and s its relative spread (0 <= s < 1). For s = 0 no draw is made and
every backend runs exactly the paper's constant-e code (bit-identical tables). The clip only
acts when e (1 + s z) leaves [0, 1], i.e. for z > (1/e - 1)/s or z < -1/s; below about 4
standard deviations (s <= (1/e - 1)/4 and s <= 1/4) it moves the mean and the standard
deviation of e_i by less than 1e-4 of e s (docs/recurrence.md).

Generator. z_i depends only on (seed, particle index in the batch, impact index), never on the
batch size, the other particles or the order of evaluation: a counter-based stream, no state.
The key of particle p is k_p = mix(mix(seed + γ) + (p + 1) γ) and draw j takes the two 53-bit
uniforms u_a = (mix(k_p + (2j + 1) γ) >> 11 + 1) 2^-53 in (0, 1] and
u_b = (mix(k_p + (2j + 2) γ) >> 11) 2^-53 in [0, 1) to z = sqrt(-2 ln u_a) cos(2π u_b)
(Box-Muller, one of the pair), where mix is the SplitMix64 finaliser (Steele, Lea & Flood 2014)
and γ = 0x9E3779B97F4A7C15, all arithmetic modulo 2^64. The impact index counts every impact
of the particle from its start, those of a skipped transient included.

Summed chatter. The reference sums a chatter sequence below its ``lock_velocity`` exactly
(:mod:`bullet_salt.backends.reference.chatter`): those hops end in impacts too, each with its own e, but
they are not rows. They draw from a sub-stream of their own, with key
mix(k_p ^ mix(j + δ)) for the sequence that follows impact j (δ = 0x632BE59BD9B4E019; hop h
uses draw h of it), so every recorded impact keeps draw j of the particle's stream.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["LAW", "GENERATOR", "stream_key", "chatter_key", "standard_normal", "restitution_draw",
           "restitutions", "scatter_attrs"]

#: what ``attrs["restitution_scatter"]`` says about the law and the generator
LAW = "e_i = clip(e * (1 + spread * z_i), 0, 1), z_i standard normal, one draw per impact"
GENERATOR = ("splitmix64 counter hash of (seed, particle index, impact index), Box-Muller "
             "(bullet_salt.scatter)")

_MASK = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
_G = np.uint64(_GAMMA)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE, _TWO = np.uint64(1), np.uint64(2)
_U53 = 2.0 ** -53


def _mix_py(z: int) -> int:
    """SplitMix64 finaliser on Python ints (mod 2^64)."""
    z &= _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def stream_key(seed: int, particle: int) -> np.uint64:
    """Key k_p of particle ``particle`` (index in the batch) for ``seed`` (integers >= 0)."""
    k0 = _mix_py(int(seed) + _GAMMA)
    return np.uint64(_mix_py(k0 + (int(particle) + 1) * _GAMMA))


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


_CHATTER = np.uint64(0x632BE59BD9B4E019)


@njit(cache=True)
def chatter_key(key, j):
    """Key of the sub-stream of the summed chatter hops after impact ``j`` of the particle with
    stream ``key`` (module docstring)."""
    return _mix(key ^ _mix(np.uint64(j) + _CHATTER))


@njit(cache=True)
def standard_normal(key, j):
    """z_j of the stream with key ``key`` (uint64), j >= 0 (Box-Muller from two hashed counters)."""
    c = np.uint64(j) * _TWO
    a = _mix(key + (c + _ONE) * _G)
    b = _mix(key + (c + _TWO) * _G)
    ua = (float(a >> _S11) + 1.0) * _U53
    ub = float(b >> _S11) * _U53
    return math.sqrt(-2.0 * math.log(ua)) * math.cos(2.0 * math.pi * ub)


@njit(cache=True)
def restitution_draw(key, j, e, spread):
    """e_j = clip(e (1 + spread z_j), 0, 1) for impact j of the particle with stream ``key``."""
    v = e * (1.0 + spread * standard_normal(key, j))
    if v < 0.0:
        return 0.0
    if v > 1.0:
        return 1.0
    return v


def restitutions(seed: int, particle: int, n: int, e: float, spread: float) -> np.ndarray:
    """e_0 .. e_{n-1} of one particle (what both backends use; for tests and studies)."""
    key = stream_key(seed, particle)
    return np.array([restitution_draw(key, j, e, spread) for j in range(n)])


def scatter_attrs(spread: float, seed: int) -> dict:
    """``attrs["restitution_scatter"]`` of a run: the spread, the law, the generator and its seed."""
    return {"spread": float(spread), "law": LAW, "generator": GENERATOR, "seed": int(seed),
            "active": bool(spread > 0.0)}
