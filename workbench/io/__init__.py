"""Save and load demonstration sets and fitted models (``.npz`` + ``.json`` sidecar); pbdlib import.

Every file is a pair: ``name.npz`` holds the arrays (written and read with ``allow_pickle=False``)
and ``name.json`` beside it holds what a person or another tool wants to read: frame names, output
names and units, frame poses, model parameters, the package version and the format version.
Loading checks both and raises ``ValueError`` naming the file and what is wrong.

Submodules: ``files`` the format constants, file paths and the low-level pair reading/writing
and checks (``to_json``, ``write_sidecar``); ``datasets`` ``save_dataset``/``load_dataset``;
``models`` ``save_model``/``load_model``; ``pbdlib`` the pbdlib-matlab ``.mat`` importers;
``bag_import`` ``import_bags`` (ROS 1 / ROS 2 bags, read by ``bags`` and resolved through the
transform tree by ``tf_tree``; imported on first use, as ``rosbags`` takes a while to load);
``bag_writing`` writes transform streams as bags; ``csv_import`` ``import_csv`` (one CSV file per
demonstration).
"""

from __future__ import annotations

from workbench.io.csv_import import import_csv
from workbench.io.datasets import load_dataset, save_dataset
from workbench.io.files import FORMAT_VERSION, bundled_dataset_path, sidecar_path, to_json, write_sidecar
from workbench.io.models import load_model, model_task, save_model
from workbench.io.pbdlib import load_pbdlib_mat, load_pbdlib_task_params
from workbench.tasks.demoset import DemoSet

__all__ = [
    "DemoSet",
    "import_bags",
    "import_csv",
    "FORMAT_VERSION",
    "bundled_dataset_path",
    "load_dataset",
    "load_model",
    "model_task",
    "load_pbdlib_mat",
    "load_pbdlib_task_params",
    "save_dataset",
    "save_model",
    "sidecar_path",
    "to_json",
    "write_sidecar",
]


def __getattr__(name: str):
    if name == "import_bags":
        from workbench.io.bag_import import import_bags

        return import_bags
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
