"""Small typed readers for YAML input, each failing with an ``InputError`` that names
the file, the field (a dotted path) and the problem."""

import math
from pathlib import Path

import numpy as np
import yaml

from design.errors import InputError


def load_yaml(path):
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise InputError(path, "-", f"cannot read file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "-"
        raise InputError(path, where, "not valid YAML") from None
    if not isinstance(data, dict):
        raise InputError(path, "-", "top level must be a mapping")
    return data, text


class Reader:
    """Reads fields of one mapping of one file; ``field`` paths are dotted."""

    def __init__(self, file, data, prefix=""):
        self.file, self.data, self.prefix = file, data, prefix

    def path(self, key):
        return f"{self.prefix}{key}" if not self.prefix else f"{self.prefix}.{key}"

    def fail(self, key, problem):
        raise InputError(self.file, self.path(key) if key else (self.prefix or "-"), problem)

    def check_keys(self, required, optional=()):
        if not isinstance(self.data, dict):
            self.fail(None, "must be a mapping")
        for key in self.data:
            if key not in required and key not in optional:
                known = ", ".join(sorted((*required, *optional)))
                self.fail(key, f"unknown field (known: {known})")
        for key in required:
            if key not in self.data:
                self.fail(key, "missing field")

    def has(self, key):
        return key in self.data

    def sub(self, key):
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            self.fail(key, "must be a mapping")
        return Reader(self.file, value, self.path(key))

    def string(self, key):
        value = self.data.get(key)
        if not isinstance(value, str) or not value:
            self.fail(key, "must be a non-empty string")
        return value

    def number(self, key, default=None, positive=False, nonneg=False, lo=None, hi=None):
        value = self.data.get(key, default)
        return checked_number(self, key, value, positive, nonneg, lo, hi)

    def integer(self, key, default=None, lo=None, hi=None):
        value = self.data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(key, f"must be in [{lo}, {hi}], got {value}")
        return value

    def vector(self, key, length, default=None, positive=False):
        value = self.data.get(key, default)
        if not isinstance(value, list) or len(value) != length:
            self.fail(key, f"must be a list of {length} numbers, got {value!r}")
        return np.array([checked_number(self, f"{key}[{i}]", v, positive) for i, v in enumerate(value)])

    def weight(self, key, size, default=None):
        """A weight matrix: a list of ``size`` diagonal entries or a ``size``x``size``
        symmetric matrix; must be positive definite."""
        value = self.data.get(key, default)
        if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
            if len(value) != size or any(len(r) != size for r in value):
                self.fail(key, f"must be {size}x{size} (or {size} diagonal entries)")
            mat = np.array([[checked_number(self, f"{key}[{i}][{j}]", v) for j, v in enumerate(r)]
                            for i, r in enumerate(value)])
            if not np.allclose(mat, mat.T, rtol=0, atol=1e-12):
                self.fail(key, "must be symmetric")
        elif isinstance(value, list):
            if len(value) != size:
                self.fail(key, f"must have {size} diagonal entries (or be {size}x{size}), got {len(value)}")
            mat = np.diag([checked_number(self, f"{key}[{i}]", v) for i, v in enumerate(value)])
        else:
            self.fail(key, f"must be a list of {size} diagonal entries or a {size}x{size} matrix")
        if np.linalg.eigvalsh(mat).min() <= 0:
            self.fail(key, "must be positive definite")
        return mat

    def choice(self, key, options, default):
        value = self.data.get(key, default)
        if value not in options:
            self.fail(key, f"must be one of {', '.join(options)}, got {value!r}")
        return value

    def flag(self, key, default=False):
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false, got {value!r}")
        return value


def checked_number(reader, key, value, positive=False, nonneg=False, lo=None, hi=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        reader.fail(key, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        reader.fail(key, f"must be finite, got {value!r}")
    if positive and value <= 0:
        reader.fail(key, f"must be > 0, got {value!r}")
    if nonneg and value < 0:
        reader.fail(key, f"must be >= 0, got {value!r}")
    if lo is not None and value < lo or hi is not None and value > hi:
        reader.fail(key, f"must be in [{lo}, {hi}], got {value!r}")
    return value
