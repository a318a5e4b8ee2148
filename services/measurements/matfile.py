"""MATLAB .mat files: the named variables of :mod:`services.measurements.arrays` (vectors and
matrices as channels, ``fs`` as the rate, ``t`` as the time vector).

Version 5 / 7 files (MATLAB's default ``save``) are read with scipy, each variable whole, as scipy
reads them. Version 7.3 files (``save -v7.3``, the only kind that holds variables over 2 GB, so
the kind long recordings come in) are HDF5 and are read with h5py by slices, never whole: h5py is
the HDF5 binding the scientific Python stack relies on, and the only way to stream such a file.
MATLAB stores arrays column-major, so h5py sees an N-by-k matrix as k-by-N: the samples are taken
along the longer axis, as for every matrix here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.measurements.arrays import ArrayFile
from services.measurements.errors import MeasurementError

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path) -> bool:
    # An HDF5 superblock sits at 0, 512, 1024, ... (MATLAB 7.3 puts its text header in the first 512 bytes).
    with open(path, "rb") as f:
        for offset in (0, 512, 1024, 2048):
            f.seek(offset)
            if f.read(8) == HDF5_SIGNATURE:
                return True
    return False


@dataclass
class MatFile(ArrayFile):
    format: str = ".mat file"
    _h5: object = None

    @classmethod
    def open(cls, path) -> "MatFile":
        self = cls(path)
        try:
            hdf5 = _is_hdf5(self.path)
        except OSError as exc:
            raise MeasurementError(self.path, f"cannot read: {exc.strerror or exc}") from None
        if hdf5:
            self._open_v73()
        else:
            self._open_v5()
        return self

    def _open_v5(self) -> None:
        from scipy.io import loadmat

        try:
            variables = loadmat(self.path, squeeze_me=True, struct_as_record=False, mat_dtype=False)
        except (ValueError, TypeError, OSError, EOFError, NotImplementedError) as exc:
            raise MeasurementError(self.path, f"not a readable MATLAB file ({exc})") from None
        arrays = {k: v for k, v in variables.items() if not k.startswith("__") and isinstance(v, (np.ndarray, float, int))}
        self.add_arrays({k: np.asarray(v) for k, v in arrays.items()})

    def _open_v73(self) -> None:
        import h5py

        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise MeasurementError(self.path, f"not a readable MATLAB 7.3 (HDF5) file ({exc})") from None
        self._h5 = f
        self.format = "MATLAB 7.3 file"
        arrays = {name: obj for name, obj in f.items()
                  if isinstance(obj, h5py.Dataset) and not name.startswith("#") and obj.dtype.kind in "fiu"}
        self.add_arrays(arrays)

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None
