"""Suites by name, file or object: what the environments and :func:`gapsim.simulate`
accept as ``suite``."""

from __future__ import annotations

import os
from pathlib import Path

from gapsim._gapsim import Suite, generate_suite, load_suite

#: The named suites and their scenarios per type.
SUITE_NAMES: dict[str, int] = {"synth-test14-random": 20, "synth-val14": 100, "synth-train": 300}

_generated: dict[tuple[str, int, int], Suite] = {}


def _cache_dirs() -> list[Path]:
    dirs = []
    if "GAPSIM_DATA" in os.environ:
        dirs.append(Path(os.environ["GAPSIM_DATA"]) / "suites")
    dirs.append(Path.cwd() / "data" / "suites")
    return dirs


def resolve_suite(
    suite: Suite | str | os.PathLike[str], seed: int = 0, per_type: int | None = None
) -> Suite:
    """The :class:`Suite` of ``suite``.

    * a :class:`Suite` is returned as is;
    * an existing file is loaded (a binary suite ``.bin``, or one scenario ``.json``);
    * a suite name (``synth-test14-random``, ``synth-val14``, ``synth-train``) is read from
      the command line's cache ``{name}-seed{seed}-n{per_type}.bin`` in
      ``$GAPSIM_DATA/suites`` or ``./data/suites`` when there, else generated (``per_type``
      scenarios of each of the 14 types, the suite's own size by default) and kept in
      memory for the process.

    Raises ``ValueError`` for anything else.
    """
    if isinstance(suite, Suite):
        return suite
    if not isinstance(suite, (str, os.PathLike)):
        raise ValueError(f"suite must be a Suite, a suite file or a suite name, got {suite!r}")
    path = Path(suite)
    if path.is_file():
        return load_suite(str(path))
    name = str(suite)
    if name not in SUITE_NAMES:
        raise ValueError(
            f"suite '{name}' is neither a file nor a suite name ({', '.join(SUITE_NAMES)})"
        )
    n = SUITE_NAMES[name] if per_type is None else per_type
    key = (name, seed, n)
    if key not in _generated:
        cached = [d / f"{name}-seed{seed}-n{n}.bin" for d in _cache_dirs()]
        found = next((p for p in cached if p.is_file()), None)
        _generated[key] = (
            load_suite(str(found)) if found else generate_suite(name, seed=seed, per_type=n)
        )
    return _generated[key]
