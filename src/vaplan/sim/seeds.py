"""Seeds of the simulated cells: one 64-bit seed from any parts, the same in every process."""

from __future__ import annotations

import hashlib

__all__ = ["seed_of"]


def seed_of(*parts) -> int:
    """A 64-bit seed from ``parts`` (their ``str`` joined by ``/``, hashed with SHA-256).

    A trial's layout, sensor noise and operator noise are drawn from seeds of ``(seed, trial_id,
    node, mode, ...)``, so a trial is reproducible whatever ran before it and in whichever process.

    Parameters
    ----------
    *parts : object
        What the seed depends on.

    Returns
    -------
    int
        A seed in ``[0, 2**64)``.

    Examples
    --------
    >>> seed_of(0, "data-op1-001") == seed_of("0/data-op1-001")
    True
    """
    return int.from_bytes(hashlib.sha256("/".join(map(str, parts)).encode()).digest()[:8], "little")
