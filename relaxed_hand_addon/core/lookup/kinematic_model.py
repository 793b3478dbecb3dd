"""The kinematic model (paper 4.2): the sampled grid, its lookup, and its file.

Lookup: find the four samples around (inclination, rotation) by the grid's
spacing, then interpolate bilinearly on the samples' *actual* coordinates:
along rotation within each of the two rows (each row's own stored rotations
and inclinations), then along inclination between the two rows.  Rotation
wraps at +-180 degrees; the pole rows hold one pose each, so the result is
continuous there whatever the rotation.

File: a NumPy ``.npz`` (zip, CRC-checked) with the grid arrays and one JSON
metadata record (format name and version, DOF names, units, grid spacing,
sampler, tuned hand with its report and geometry, and a SHA-256 of the
arrays).  :func:`load_model` checks all of it and refuses anything less.  The
members are stored, not deflated: float32 angles deflate to only 78 % of their
size, and deflating cost a build 0.1 s and every first read of a model 13 ms
(measured); files written deflated before still load.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import tempfile
import zipfile
from dataclasses import dataclass, field, replace

import numpy as np

from ..hand.dofs import DOF_NAMES, N_DOF
from ..errors import ModelFileError, RelaxedHandError
from .fine_columns import FoldColumns, evaluate as evaluate_fine, evaluate_one as evaluate_fine_one
from .grid import grid_axes
from ..tuning import TunedHand

FORMAT_NAME = "relaxed-hand-kinematic-model"
FORMAT_VERSION = 3
# Version 2 files (before the physiological passive model) load as the paper's model.
READABLE_VERSIONS = (2, 3)
_GRID_ARRAYS = ("inclinations", "rotations", "angles")
_FINE_PREFIX = "fine_"
_ARRAYS = _GRID_ARRAYS + tuple(_FINE_PREFIX + k for k in FoldColumns.ARRAYS)
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class KinematicModel:
    """A sampled grid of relaxed poses for one tuned hand (angles in radians)."""

    hand: TunedHand
    inclinations: np.ndarray  # (I, R) actual inclination of each sample
    rotations: np.ndarray  # (I, R) actual rotation of each sample
    angles: np.ndarray  # (I, R, 23)
    step_deg: float
    sampler: str
    build_seconds: float = 0.0
    metadata: dict = field(default_factory=dict)
    fine: FoldColumns = None  # fine columns across the snaps (static sampler)

    def with_hand(self, hand, build_seconds=None):
        """This grid with ``hand`` as its tuned hand (the same statics, e.g. with its damping
        fitted since), and the build's time if given."""
        return replace(self, hand=hand, build_seconds=self.build_seconds if build_seconds is None else build_seconds)

    def __post_init__(self):
        n_i, n_r = self.inclinations.shape
        if self.rotations.shape != (n_i, n_r) or self.angles.shape != (n_i, n_r, N_DOF):
            raise RelaxedHandError("The kinematic model's arrays have inconsistent shapes.")
        step = math.radians(self.step_deg)
        nominal = -math.pi + step * np.arange(n_r)
        # Unwrap each sample's rotation next to its nominal column and append
        # the wrapped first column at +360 degrees, so a cell never straddles.
        rot = nominal + np.remainder(self.rotations - nominal + math.pi, TWO_PI) - math.pi
        rot_x = np.concatenate([rot, rot[:, :1] + TWO_PI], axis=1)
        inc_x = np.concatenate([self.inclinations, self.inclinations[:, :1]], axis=1)
        # One float64 copy of the angles (a stored float32 grid converts on the way), and
        # ``angles`` a view of it: megabytes copied twice were a fifth of a decode.
        ang_x = np.empty((n_i, n_r + 1, N_DOF))
        ang_x[:, :n_r] = self.angles
        ang_x[:, n_r] = self.angles[:, 0]
        put = object.__setattr__
        put(self, "angles", ang_x[:, :n_r])
        fine = FoldColumns.empty() if self.fine is None else self.fine
        fine.check(n_i, n_r)
        put(self, "fine", fine)
        put(self, "_fine", fine.tables(n_i, n_r))
        put(self, "_step", step)
        put(self, "_n", (n_i, n_r))
        put(self, "_rot", rot_x)
        put(self, "_inc", inc_x)
        put(self, "_ang", ang_x)
        put(self, "_rot_flat", rot_x.ravel())
        put(self, "_inc_flat", inc_x.ravel())
        put(self, "_ang_flat", ang_x.reshape(-1, N_DOF))

    @property
    def shape(self):
        """(rows, columns) of the grid."""
        return self._n

    @property
    def side(self):
        return self.hand.side

    def lookup(self, inclination: float, rotation: float) -> np.ndarray:
        """The (23,) relaxed angles (radians, DOF_NAMES order) at one forearm orientation."""
        step = self._step
        n_i, n_r = self._n
        x = ((rotation + math.pi) % TWO_PI) / step
        col = int(x)
        if col >= n_r:
            col = n_r - 1
        r = -math.pi + (rotation + math.pi) % TWO_PI
        row = int((inclination + 0.5 * math.pi) / step)
        row = 0 if row < 0 else (n_i - 2 if row > n_i - 2 else row)
        s = self._fine["strip_map"][row, col]
        if s >= 0:
            return evaluate_fine_one(self._fine, s, float(inclination), r)
        R, Inc, A = self._rot, self._inc, self._ang
        r00, r01, r10, r11 = R[row, col], R[row, col + 1], R[row + 1, col], R[row + 1, col + 1]
        u0 = (r - r00) / (r01 - r00)
        u1 = (r - r10) / (r11 - r10)
        i0 = Inc[row, col] + u0 * (Inc[row, col + 1] - Inc[row, col])
        i1 = Inc[row + 1, col] + u1 * (Inc[row + 1, col + 1] - Inc[row + 1, col])
        a0 = A[row, col]
        a1 = A[row + 1, col]
        q0 = a0 + u0 * (A[row, col + 1] - a0)
        q1 = a1 + u1 * (A[row + 1, col + 1] - a1)
        v = (inclination - i0) / (i1 - i0)
        return q0 + v * (q1 - q0)

    def lookup_many(self, inclinations: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """Vectorised lookup: (N,) and (N,) radians -> (N, 23)."""
        inc = np.asarray(inclinations, dtype=float).ravel()
        rot = np.asarray(rotations, dtype=float).ravel()
        if inc.shape != rot.shape:
            raise ValueError("inclinations and rotations must have the same length")
        step = self._step
        n_i, n_r = self._n
        width = n_r + 1
        wrapped = np.remainder(rot + math.pi, TWO_PI)
        col = np.minimum((wrapped / step).astype(np.intp), n_r - 1)
        r = wrapped - math.pi
        row = np.clip(((inc + 0.5 * math.pi) / step).astype(np.intp), 0, n_i - 2)
        f00 = row * width + col
        f10 = f00 + width
        R, Inc, A = self._rot_flat, self._inc_flat, self._ang_flat
        r00, r01, r10, r11 = R[f00], R[f00 + 1], R[f10], R[f10 + 1]
        u0 = (r - r00) / (r01 - r00)
        u1 = (r - r10) / (r11 - r10)
        i0 = Inc[f00] + u0 * (Inc[f00 + 1] - Inc[f00])
        i1 = Inc[f10] + u1 * (Inc[f10 + 1] - Inc[f10])
        v = ((inc - i0) / (i1 - i0))[:, None]
        a00, a01, a10, a11 = A[f00], A[f00 + 1], A[f10], A[f10 + 1]
        q0 = a00 + u0[:, None] * (a01 - a00)
        q1 = a10 + u1[:, None] * (a11 - a10)
        q0 += v * (q1 - q0)
        s = self._fine["strip_map"][row, col]
        fine = np.nonzero(s >= 0)[0]
        if len(fine):
            q0[fine] = evaluate_fine(self._fine, s[fine], inc[fine], r[fine])
        return q0

    # --- storage -------------------------------------------------------------

    def _metadata(self):
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "dof_names": list(DOF_NAMES),
            "units": {"angles": "rad", "inclinations": "rad", "rotations": "rad", "lengths": "m", "mass": "kg"},
            "grid": {"rows": "inclination", "columns": "rotation", "step_deg": self.step_deg, "shape": list(self._n)},
            "sampler": self.sampler,
            "build_seconds": self.build_seconds,
            "hand": self.hand.to_dict(),
            "checksum_sha256": _checksum(*self._arrays().values()),
            **({"extra": self.metadata} if self.metadata else {}),
        }

    def _arrays(self):
        out = {k: getattr(self, k) for k in _GRID_ARRAYS}
        out.update({_FINE_PREFIX + k: getattr(self.fine, k) for k in FoldColumns.ARRAYS})
        return out

    def to_bytes(self) -> bytes:
        """The model file's bytes (see module doc)."""
        buf = io.BytesIO()
        meta = json.dumps(self._metadata(), sort_keys=True)
        np.savez(buf, **{k: _stored(v) for k, v in self._arrays().items()}, metadata=np.array(meta))
        return buf.getvalue()

    def save(self, path: str) -> None:
        """Write the model file atomically (a temp file renamed into place)."""
        path = os.fspath(path)
        data = self.to_bytes()
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix=".relaxed_hand_", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a model file is not
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path


# Angles are stored as float32 (1e-7 rad, far below any visible difference),
# which halves the file.
STORED_FLOAT = np.float32


def _stored(a):
    a = np.asarray(a)
    return np.ascontiguousarray(a.astype(STORED_FLOAT if a.dtype.kind == "f" else np.int64, copy=False))


def _checksum(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        a = _stored(a)  # no copy for arrays as read from a file
        h.update(str(a.shape).encode())
        h.update(a.data)
    return h.hexdigest()


def model_from_bytes(data: bytes, source: str = "The model data") -> KinematicModel:
    """Parse model file bytes; raises ModelFileError with one sentence if invalid."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            names = set(z.files)
            missing = [k for k in _ARRAYS + ("metadata",) if k not in names]
            if missing:
                raise ModelFileError(f"{source} is not a Relaxed Hand model (missing {', '.join(missing)}).")
            arrays = {k: z[k] for k in _ARRAYS}  # each read into an array of its own
            meta_text = str(z["metadata"])
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, zipfile.LargeZipFile) as exc:
        raise ModelFileError(f"{source} is truncated or corrupted ({type(exc).__name__}).") from None
    except Exception as exc:  # zlib and CRC errors surface under several types
        raise ModelFileError(f"{source} is truncated or corrupted ({type(exc).__name__}).") from None
    try:
        meta = json.loads(meta_text)
    except ValueError:
        raise ModelFileError(f"{source} has an unreadable metadata record.") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{source} is not a Relaxed Hand kinematic model.")
    version = meta.get("format_version")
    if version not in READABLE_VERSIONS:
        if isinstance(version, int) and version > FORMAT_VERSION:
            raise ModelFileError(
                f"{source} uses format version {version}, newer than this Relaxed Hand reads "
                f"({FORMAT_VERSION}); update the add-on or rebuild the model."
            )
        if isinstance(version, int) and 0 < version < min(READABLE_VERSIONS):
            raise ModelFileError(
                f"{source} uses format version {version}, from an older Relaxed Hand; rebuild the model."
            )
        raise ModelFileError(f"{source} has an unsupported format version {version!r}.")
    if meta.get("dof_names") != list(DOF_NAMES):
        raise ModelFileError(f"{source} was made for a different set of joints.")
    try:
        step = float(meta["grid"]["step_deg"])
        inc_axis, rot_axis = grid_axes(step)
    except (KeyError, TypeError, ValueError, RelaxedHandError):
        raise ModelFileError(f"{source} has an invalid grid description.") from None
    shape = (len(inc_axis), len(rot_axis))
    I, R, A = arrays["inclinations"], arrays["rotations"], arrays["angles"]
    if I.shape != shape or R.shape != shape or A.shape != shape + (N_DOF,):
        raise ModelFileError(
            f"{source} has arrays of the wrong shape for a {step:g}-degree grid "
            f"(expected {shape[0]}x{shape[1]}x{N_DOF}, got {'x'.join(map(str, A.shape))})."
        )
    integer = {_FINE_PREFIX + k for k in ("strips", "segments", "signatures")}
    for name, arr in arrays.items():
        kind = "i" if name in integer else "f"
        if arr.dtype.kind != kind or not np.all(np.isfinite(arr)):
            raise ModelFileError(f"{source} has non-finite or non-numeric {name.replace('_', ' ')}.")
    if meta.get("checksum_sha256") != _checksum(*(arrays[k] for k in _ARRAYS)):
        raise ModelFileError(f"{source} is corrupted (its checksum does not match its data).")
    try:
        hand = TunedHand.from_dict(meta["hand"])
    except RelaxedHandError as exc:
        raise ModelFileError(f"{source} has an invalid hand record: {exc}") from None
    except (KeyError, TypeError):
        raise ModelFileError(f"{source} has no hand record.") from None
    sampler = meta.get("sampler")
    if sampler not in ("static", "sweep"):
        raise ModelFileError(f"{source} names an unknown sampler {sampler!r}.")
    try:
        return KinematicModel(
            hand=hand,
            inclinations=I.astype(float),
            rotations=R.astype(float),
            angles=A,  # converted to float64 once, by __post_init__
            fine=FoldColumns(**{
                k: arrays[_FINE_PREFIX + k].astype(np.intp if _FINE_PREFIX + k in integer else float)
                for k in FoldColumns.ARRAYS
            }),
            step_deg=step,
            sampler=sampler,
            build_seconds=float(meta.get("build_seconds", 0.0)),
            metadata=dict(meta.get("extra", {})),
        )
    except RelaxedHandError as exc:
        raise ModelFileError(f"{source} is inconsistent: {exc}") from None


def load_model(path: str) -> KinematicModel:
    """Read a model file written by :meth:`KinematicModel.save`, with full checks."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise ModelFileError(f"The model file {path} does not exist.") from None
    except OSError as exc:
        raise ModelFileError(f"The model file {path} cannot be read ({exc.strerror}).") from None
    return model_from_bytes(data, source=f"The model file {os.path.basename(path)}")
