"""What the single and the vector environments report alike, named from the system's
declaration: the ``info`` keys of the float info block and the termination reasons. The
arguments are validated in :mod:`ctc_gym.envs.options`, the episode tables built in
:mod:`ctc_gym.envs.tables`.
"""

from __future__ import annotations

from ..models.base import System
from . import _kernels as K  # noqa: N812 - short name for the kernel module
from .layout import info_index
from .options import EnvOptions as EnvOptions  # the name layout.py's annotations import from here

TERMINATION_REASONS = {
    K.TERM_NONFINITE: "non_finite_state",
    K.TERM_CONSTRAINT: "constraint_violated",
    K.TERM_TRACKING: "output_off_path",
    K.TERM_BOUNDS: "observation_out_of_bounds",
}
#: Where an old name of a termination reason that a system keeps (``System.aliases``) is
#: reported, beside ``info["termination_reason"]``.
LEGACY_REASON_KEY = "legacy_termination_reason"
#: The name :func:`~ctc_gym.envs.layout.info_fields` gives the reward term of the derived
#: quantities; ``info`` reports it under the system's own name (``System.derived_term``).
LAYOUT_DERIVED_TERM = "reward_swing"


def info_keys(opts: EnvOptions) -> tuple[int, list[tuple[str, int | slice]]]:
    """:func:`~ctc_gym.envs.layout.info_index` with the system's names: the width of the float
    info block and, per ``info`` key, the column (size 1) or slice it reads. The derived
    quantities' reward term is ``System.derived_term``; each alias of an info key that the system
    keeps (``System.aliases``) follows, reading the same column as the key it stands for."""
    width, keys = info_index(opts)
    system = opts.system
    keys = [(system.derived_term if k == LAYOUT_DERIVED_TERM else k, at) for k, at in keys]
    at = dict(keys)
    keys += [(old, at[new]) for new, old in system.aliases.items() if new in at]
    return width, keys


def termination_info(system: System, code: int) -> dict[str, str]:
    """The ``info`` entries of a termination with kernel code ``code``: its
    ``termination_reason`` and, when the system keeps an old name of that reason
    (``System.aliases``), the old name under :data:`LEGACY_REASON_KEY`."""
    reason = TERMINATION_REASONS[code]
    out = {"termination_reason": reason}
    if reason in system.aliases:
        out[LEGACY_REASON_KEY] = system.aliases[reason]
    return out
