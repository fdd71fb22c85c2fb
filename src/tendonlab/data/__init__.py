"""Datasets of (cable displacements, tip positions): the :class:`Dataset`, its file formats and its
rules. No robots here: collecting a dataset from a robot is :func:`tendonlab.control.collect`."""

from tendonlab.data.dataset import Dataset, read_dataset
from tendonlab.data.formats import FORMATS, detect_format, write_dataset
from tendonlab.data.validation import DatasetError, now_iso, validate

__all__ = ["FORMATS", "Dataset", "DatasetError", "detect_format", "now_iso", "read_dataset", "validate", "write_dataset"]
