"""The backend registry under its former import path.

The registry itself is :mod:`lanegame.adapters.registry` (name -> backend, capabilities, lazy
adapter imports); this module re-exports it so ``from lanegame.evaluation.backends import
get_backend`` keeps working. New code imports :mod:`lanegame.adapters.registry`.
"""

from __future__ import annotations

from ..adapters.registry import BACKENDS, Backend, backend_names, drive, get_backend

__all__ = ["BACKENDS", "Backend", "backend_names", "drive", "get_backend"]
