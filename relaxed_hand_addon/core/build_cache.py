"""A folder of built models, keyed by everything a build depends on.

The characters of a production come back shot after shot: the same rig, the same hand, the
same settings give the same model (the build is deterministic), so a batch builds each hand
once and the other shots load it.  The key is a hash of the build's inputs: the measured
geometry (full precision), the set points, the stiffness scales, the grid step, the passive
model, tenodesis, the physiological law's springs, the model file format and the add-on
version; any change is a miss.  Files
are written atomically, so workers sharing the folder never read half a model; a file that
does not load (truncated, another version) counts as a miss and is rebuilt over.
"""

import hashlib
import json
import os

from .errors import ModelFileError
from .lookup.kinematic_model import FORMAT_VERSION, load_model
from .physics import passive as passive_law

SUFFIX = ".rhand"


def key(geometry, set_points, stiffness_scale, grid_step, passive, tenodesis, version):
    """The cache key (hex) of one build's inputs."""
    record = {
        "geometry": geometry.to_dict(),
        "set_points": [float(x) for x in set_points] if set_points is not None else None,
        "stiffness_scale": {k: float(v) for k, v in sorted((stiffness_scale or {}).items())},
        "grid_step": float(grid_step),
        "passive": passive,
        "tenodesis": bool(tenodesis) if passive == "physiological" else False,
        "format": FORMAT_VERSION,
        "version": version,
        # What a build makes of the same inputs: a cache filled before the cubic springs
        # holds staircase models.
        "spring_law": passive_law.DEFAULT_LAW if passive == "physiological" else None,
    }
    # repr keeps every bit of the floats (json's float repr is the shortest exact one).
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=repr).encode()).hexdigest()


def path(folder, cache_key):
    return os.path.join(folder, cache_key[:40] + SUFFIX)


def load(folder, cache_key):
    """The cached model, or None (no file, or one that does not load)."""
    p = path(folder, cache_key)
    if not os.path.isfile(p):
        return None
    try:
        return load_model(p)
    except (ModelFileError, OSError):
        return None


def store(folder, cache_key, model):
    """Save a built model under its key (atomically); returns the path."""
    os.makedirs(folder, exist_ok=True)
    return model.save(path(folder, cache_key))
