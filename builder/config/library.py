"""The material library: piezoelectric material data in the material's own axes.

Part of the configuration layer: every physical number of a material lives in
``builder/data/materials.toml`` (or a ``[materials.NAME]`` table of a case file).

Constitutive law in the e-form (paper Eqs 1-2)::

    T = [c] S - [e]^T E        (stress, Pa)
    D = [e] S + [eps] E        (electric displacement, C/m^2)

Voigt order: xx, yy, zz, yz, xz, xy with engineering shear strains, so that the
paper's e15 sits at (row 1, column 5) and e24 at (2, 4).  ``c`` is the stiffness at
constant field [Pa], ``e`` the stress constants [C/m^2], ``eps`` the permittivity at
constant strain [F/m].
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..errors import Problem

EPS0 = 8.8541878128e-12
"""Vacuum permittivity [F/m] (CODATA 2018)."""

# Voigt index -> tensor index pair.
VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


@dataclass(frozen=True)
class Material:
    """A linear piezoelectric material in its own axes (1 = draw, 3 = poling).

    name : library key
    c    : (6, 6) elastic stiffness at constant E [Pa]
    e    : (3, 6) piezoelectric stress constants [C/m^2]
    eps  : (3, 3) permittivity at constant strain [F/m]
    rho  : mass density [kg/m^3]
    source : citation of the numbers
    """

    name: str
    c: np.ndarray
    e: np.ndarray
    eps: np.ndarray
    rho: float
    source: str = ""

    def __post_init__(self):
        for a in (self.c, self.e, self.eps):
            a.setflags(write=False)


def isotropic_compliance(E: float, nu: float) -> np.ndarray:
    """(6, 6) compliance s [1/Pa] of an isotropic solid (engineering shear)."""
    G = E / (2.0 * (1.0 + nu))
    s = np.zeros((6, 6))
    s[:3, :3] = -nu / E
    s[np.arange(3), np.arange(3)] = 1.0 / E
    s[np.arange(3, 6), np.arange(3, 6)] = 1.0 / G
    return s


def from_engineering(name: str, E: float, nu: float, rho: float, d: np.ndarray,
                     eps_T: np.ndarray, source: str = "") -> Material:
    """Material from isotropic E, nu, strain constants d (3x6, C/N) and eps_T (3x3, F/m).

    e = d c and eps_S = eps_T - d c d^T (IEEE Std 176 conversions).
    """
    c = np.linalg.inv(isotropic_compliance(E, nu))
    c = 0.5 * (c + c.T)
    e = d @ c
    eps_S = eps_T - d @ c @ d.T
    return Material(name, c, e, 0.5 * (eps_S + eps_S.T), float(rho), source)


# ---------------------------------------------------------------------------------
# Library loading and checking
# ---------------------------------------------------------------------------------

_ENGINEERING_KEYS = ("E", "nu", "rho", "d31", "d32", "d33", "d15", "d24",
                     "eps11_T_rel", "eps22_T_rel", "eps33_T_rel")


def _is_pd(a: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(0.5 * (a + a.T))
        return bool(np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * np.abs(a).max()))
    except np.linalg.LinAlgError:
        return False


def parse_material(name: str, table: dict, field: str, problems: list[Problem]) -> Material | None:
    """Build a Material from a TOML table, appending every problem found to ``problems``
    (unknown keys too, with the closest allowed key as a "did you mean")."""
    import difflib
    form = table.get("form", "engineering")
    allowed = ("form", "source", "description") + (_ENGINEERING_KEYS if form == "engineering" else
                                                    ("c", "e", "eps_S", "rho"))
    for k in table:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), list(allowed), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            problems.append(Problem(f"{field}.{k}", table[k], f"unknown key; {hint}allowed keys are {list(allowed)}"))
    source = str(table.get("source", ""))
    n0 = len(problems)
    if form == "engineering":
        vals = {}
        for k in _ENGINEERING_KEYS:
            v = table.get(k)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                problems.append(Problem(f"{field}.{k}", v, "a finite number is required"))
            else:
                vals[k] = float(v)
        if len(problems) > n0:
            return None
        if vals["E"] <= 0:
            problems.append(Problem(f"{field}.E", vals["E"], "Young's modulus must be > 0 Pa"))
        if not (-1.0 < vals["nu"] < 0.5):
            problems.append(Problem(f"{field}.nu", vals["nu"], "Poisson's ratio must lie in (-1, 0.5)"))
        if vals["rho"] <= 0:
            problems.append(Problem(f"{field}.rho", vals["rho"], "density must be > 0 kg/m^3"))
        for k in ("eps11_T_rel", "eps22_T_rel", "eps33_T_rel"):
            if vals[k] < 1.0:
                problems.append(Problem(f"{field}.{k}", vals[k], "relative permittivity must be >= 1"))
        if len(problems) > n0:
            return None
        d = np.zeros((3, 6))
        d[2, 0], d[2, 1], d[2, 2] = vals["d31"], vals["d32"], vals["d33"]
        d[0, 4], d[1, 3] = vals["d15"], vals["d24"]
        eps_T = EPS0 * np.diag([vals["eps11_T_rel"], vals["eps22_T_rel"], vals["eps33_T_rel"]])
        mat = from_engineering(name, vals["E"], vals["nu"], vals["rho"], d, eps_T, source)
    elif form == "full":
        try:
            c = np.asarray(table["c"], dtype=float)
            e = np.asarray(table["e"], dtype=float)
            eps = np.asarray(table["eps_S"], dtype=float)
            rho = float(table["rho"])
        except (KeyError, TypeError, ValueError) as exc:
            problems.append(Problem(field, f"missing or non-numeric {exc}",
                                    "form 'full' needs c (6x6, Pa), e (3x6, C/m^2), eps_S (3x3, F/m), rho (kg/m^3)"))
            return None
        for arr, key, shape in ((c, "c", (6, 6)), (e, "e", (3, 6)), (eps, "eps_S", (3, 3))):
            if arr.shape != shape:
                problems.append(Problem(f"{field}.{key}", f"shape {arr.shape}", f"shape {shape} required"))
        if rho <= 0:
            problems.append(Problem(f"{field}.rho", rho, "density must be > 0 kg/m^3"))
        if len(problems) > n0:
            return None
        mat = Material(name, c, e, eps, rho, source)
    else:
        problems.append(Problem(f"{field}.form", form, "one of 'engineering', 'full'"))
        return None
    if not _is_pd(mat.c):
        problems.append(Problem(f"{field}.c", "not symmetric positive definite",
                                "the elastic stiffness must be symmetric positive definite"))
    if not _is_pd(mat.eps):
        problems.append(Problem(f"{field}.eps_S", "not symmetric positive definite",
                                "the clamped permittivity eps_S = eps_T - d c d^T must be positive definite "
                                "(coupling too strong for the permittivity)"))
    return mat if len(problems) == n0 else None


def load_library() -> dict:
    """The raw tables of the built-in material library (``builder/data/materials.toml``)."""
    text = resources.files("builder").joinpath("data/materials.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def builtin(name: str) -> Material:
    """A built-in material by name (raises ConfigError on unknown name)."""
    from ..errors import ConfigError
    lib = load_library()
    if name not in lib:
        raise ConfigError([Problem("material", name, f"one of {sorted(lib)}")])
    problems: list[Problem] = []
    mat = parse_material(name, lib[name], f"materials.{name}", problems)
    if problems:
        raise ConfigError(problems, "material library")
    return mat
