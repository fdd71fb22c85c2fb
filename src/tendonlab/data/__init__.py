"""Datasets of (cable displacements, tip positions), their file formats and their collection."""

from tendonlab.data.dataset import Dataset, DatasetError
from tendonlab.data.formats import FORMATS, detect_format, read_dataset, write_dataset

__all__ = ["FORMATS", "Dataset", "DatasetError", "detect_format", "read_dataset", "write_dataset"]
