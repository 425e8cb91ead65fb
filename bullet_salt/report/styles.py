"""The backends' line styles and display names, shared by the figures and the HTML tables
(no matplotlib import: the styles are plain dicts)."""
from __future__ import annotations

from typing import Any

__all__ = ["BACKEND_STYLE", "PAPER_STYLE", "backend_style"]

#: line style and legend label per backend; other backends get :func:`backend_style`'s fallback
BACKEND_STYLE = {"reference": {"color": "black", "ls": "-", "lw": 1.6, "label": "reference (exact)"},
                 "bullet": {"color": "tab:red", "ls": "--", "lw": 1.4, "label": "PyBullet"},
                 "mujoco": {"color": "tab:green", "ls": "-.", "lw": 1.4, "label": "MuJoCo"}}
_FALLBACK_COLORS = ("tab:purple", "tab:orange", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
_FALLBACK_DASHES = ((0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 1)))
_FALLBACK: dict[str, dict[str, Any]] = {}
PAPER_STYLE = {"color": "tab:blue", "alpha": 0.15}

def backend_style(name: str) -> dict[str, Any]:
    """Matplotlib line style (color, ls, lw) and legend ``label`` of a backend: the built-ins'
    from :data:`BACKEND_STYLE`; any other backend gets the next unused colour and dash pattern
    (in the order this process first draws them) and its name as label."""
    if name in BACKEND_STYLE:
        return dict(BACKEND_STYLE[name])
    if name not in _FALLBACK:
        i = len(_FALLBACK)
        _FALLBACK[name] = {"color": _FALLBACK_COLORS[i % len(_FALLBACK_COLORS)],
                           "ls": _FALLBACK_DASHES[i % len(_FALLBACK_DASHES)], "lw": 1.4, "label": name}
    return dict(_FALLBACK[name])
