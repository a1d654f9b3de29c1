"""Evaluation: trajectories scored as evo scores them, and suites of sequences × methods.

* :mod:`~luojia_map.evaluation.trajectory_io` reads/writes TUM, KITTI and CSV trajectories;
* :mod:`~luojia_map.evaluation.metrics` associates, aligns (SE(3) Umeyama) and scores as evo;
* :mod:`~luojia_map.evaluation.single` scores one trajectory file (``luojia evaluate``);
* :mod:`~luojia_map.evaluation.manifest` loads TOML suites; ``synthetic`` generates one;
* :mod:`~luojia_map.evaluation.methods` runs luojia, luojia-lo, kiss-icp, genz-icp, rko-lio;
* :mod:`~luojia_map.evaluation.cell` runs one (sequence, method) cell in a process of its own;
* :mod:`~luojia_map.evaluation.executors` runs cells locally or on Dask;
* :mod:`~luojia_map.evaluation.scoring` turns a cell's trajectory into its figures;
* :mod:`~luojia_map.evaluation.results` is the typed results document (``results.json``);
* :mod:`~luojia_map.evaluation.reporting` builds the tables as data and ``results.md``;
* :mod:`~luojia_map.evaluation.plots` draws the figures;
* :mod:`~luojia_map.evaluation.runner` runs a suite: resume, persistence, progress.

Heavy modules (matplotlib, peers, dask) are imported only when used.
"""

from luojia_map.evaluation.manifest import Sequence, Suite, load_manifest, parse_manifest
from luojia_map.evaluation.metrics import Evaluation, associate, ate, evaluate, rpe
from luojia_map.evaluation.trajectory_io import read_trajectory, write_kitti, write_tum

__all__ = [
    "Evaluation",
    "Sequence",
    "Suite",
    "associate",
    "ate",
    "evaluate",
    "load_manifest",
    "parse_manifest",
    "read_trajectory",
    "rpe",
    "write_kitti",
    "write_tum",
]
