"""Demonstration sets: learn from your own demonstrations (docs/demonstrations.md).

A set is the thesis's states, actions and features (thesis 4.2.1) of episodes driven on one
road, by a policy on any backend (:mod:`lanegame.demos.drive`, ``lanegame demos``), by a
person in highway-env's window (:mod:`lanegame.demos.record`, ``lanegame record``) or read
from a SUMO floating-car-data trace (:mod:`lanegame.demos.fcd`, ``lanegame demos
--from-fcd``). On disk it is a Minari dataset plus a Parquet table
(:mod:`lanegame.demos.store`); ``lanegame basis --demos SET`` learns from it.

- :class:`Demonstrations` (:mod:`lanegame.demos.format`): the steps as flat arrays, the
  road and the source; ``mu(gamma)`` the Monte Carlo feature expectations;
- :func:`load`: the set on disk (needs ``pip install 'lanegame[demos]'``; written by
  :func:`lanegame.evaluation.files.write_demonstrations`).

Importing this package imports numpy and :mod:`lanegame.grid` only; Minari, highway-env and
SUMO are imported by the functions that need them.
"""

from .format import Demonstrations
from .store import dataset_id_for, find_dataset, load

__all__ = ["Demonstrations", "dataset_id_for", "find_dataset", "load"]
