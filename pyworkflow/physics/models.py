"""Bulk free-energy models f(rho): one registry for scenes, pair settings, endpoints,
the continuum reference, tests and analysis.

A model gives f (energy/length^d), f', f'', the thermal pressure p = rho f' - f, the
spinodal (f'' = 0), the coexistence (binodal) densities of a flat interface (equal
chemical potential f' and pressure p), and, with the gradient coefficient kappa, the
flat-interface tension and width.  Closed forms where they exist (double well),
numerical otherwise (van der Waals).  ``fe_args()`` is the ``fe`` argument of
``pair_style sph/korteweg`` (:class:`pyworkflow.lammps.session.PairSettings.fe`).

Registry (``MODELS``, name -> class; ``SCENE_KEYS``: the ``[fluid]`` keys of a model):

* ``"doublewell"``: f = A (rho - rho_v)^2 (rho - rho_l)^2 (keys ``A``, ``rho_v``,
  ``rho_l``).  Coexistence at rho_v, rho_l with mu = p = 0; spinodal
  (rho_v + rho_l)/2 -+ (rho_l - rho_v)/(2 sqrt 3); tanh interface of half-width
  w = sqrt(2 kappa / A)/(rho_l - rho_v), tension gamma = sqrt(2 kappa A)(rho_l - rho_v)^3/6.
* ``"vdw"``: f = kT_eos rho ln(rho / (1 - b rho)) - a rho^2 (keys ``kT_eos``, ``a``,
  ``b``; densities 0 < rho < 1/b).  p = kT rho/(1 - b rho) - a rho^2, critical point
  rho_c = 1/(3b), kT_c = 8a/(27b); below kT_c the spinodal and the binodal are
  computed (brentq; binodal by equal p at equal mu, which is monotone in mu).

Generic interface quantities (any model with a binodal): with the excess grand
potential omega(rho) = f(rho) - mu_c rho + p_c >= 0 (zero at both coexisting
densities), a flat equilibrium profile obeys kappa rho'^2 / 2 = omega, so

  gamma = int_{rho_v}^{rho_l} sqrt(2 kappa omega) d rho,
  w = (rho_l - rho_v) / (2 max |rho'|) = (rho_l - rho_v) / (2 sqrt(2 max omega / kappa)),

the latter being the tanh half-width for the double well (its closed forms are tested
against these integrals).

:func:`from_fluid` builds the model of a scene's ``[fluid]`` table, :func:`from_fe` that
of a ``PairSettings.fe`` tuple.  Units: lj (reduced).
"""

from __future__ import annotations

import math

import numpy as np

from pyworkflow.errors import ModelError  # noqa: F401 (re-exported)


class Model:
    """Base class: subclasses define ``name``, ``params`` (scene key -> value), f, df,
    d2f, ``domain`` and may override the closed forms."""

    name = ""
    keys: tuple = ()
    domain = (0.0, math.inf)  # open interval of admissible densities

    def __init__(self, **params):
        missing = [k for k in self.keys if k not in params]
        if missing:
            raise TypeError(f"model {self.name!r} needs {', '.join(self.keys)}")
        extra = set(params) - set(self.keys)
        if extra:
            raise TypeError(f"model {self.name!r} has no parameter {sorted(extra)[0]!r}")
        self.params = {k: float(params[k]) for k in self.keys}
        self._coex = None

    def __repr__(self):
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.params.items())})"

    # -- bulk ----------------------------------------------------------------
    def f(self, rho):  # pragma: no cover - abstract
        raise NotImplementedError

    def df(self, rho):  # pragma: no cover - abstract
        raise NotImplementedError

    def d2f(self, rho):  # pragma: no cover - abstract
        raise NotImplementedError

    def p(self, rho):
        """Thermal pressure rho f' - f (energy/length^d)."""
        return rho * self.df(rho) - self.f(rho)

    def fe_args(self) -> tuple:
        """``fe`` of ``pair_style sph/korteweg`` (PairSettings.fe)."""
        return (self.name,) + tuple(self.params[k] for k in self.keys)

    def etarho(self):
        """``etarho`` of the pair style (densities of eta_v, eta_l), None: the style's
        default (the double well's rho_v, rho_l)."""
        r = self.binodal()
        return (r[0], r[1])

    # -- phase diagram ---------------------------------------------------------
    def spinodal(self) -> tuple:  # pragma: no cover - abstract
        raise NotImplementedError

    def coexistence(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def binodal(self) -> tuple:
        """(rho_v, rho_l) of the flat-interface coexistence."""
        c = self.coexistence()
        return (c["rho_v"], c["rho_l"])

    def omega(self, rho):
        """Excess grand-potential density f - mu_c rho + p_c (>= 0, zero at the binodal)."""
        c = self.coexistence()
        return self.f(rho) - c["mu"] * rho + c["p"]

    # -- flat interface (needs kappa) --------------------------------------------
    def tension(self, kappa: float) -> float:
        """Flat-interface tension int sqrt(2 kappa omega) d rho (energy/length^(d-1))."""
        rv, rl = self.binodal()
        t, w = np.polynomial.legendre.leggauss(200)
        r = 0.5 * (rl - rv) * t + 0.5 * (rl + rv)
        return float(0.5 * (rl - rv) * np.sum(w * np.sqrt(2 * kappa * np.maximum(self.omega(r), 0.0))))

    def width(self, kappa: float) -> float:
        """Interface half-width (rho_l - rho_v)/(2 max|rho'|) of the flat profile (length)."""
        from scipy.optimize import minimize_scalar

        rv, rl = self.binodal()
        res = minimize_scalar(lambda r: -self.omega(r), bounds=(rv, rl), method="bounded",
                              options=dict(xatol=1e-12 * (rl - rv)))
        om = float(self.omega(res.x))
        return (rl - rv) / (2.0 * math.sqrt(2.0 * om / kappa))

    def pressure_floor(self) -> float:
        """-min over the binodal interval [rho_v, rho_l] of p(rho) - omega(rho), 0 if it is
        >= 0 there (energy/length^d).  p - kappa |grad rho|^2 / 2 is the pressure that
        multiplies grad W in the SPH force and sets the grid-scale mass curvature of the
        discrete F_h (~ 2 (p - kappa |grad rho|^2/2) W_hat(k) / rho^2); through a flat
        equilibrium interface kappa |grad rho|^2 / 2 = omega(rho), so this is the smallest
        background pressure P0 that makes it non-negative at every density of an
        interface.  Below it the fixed-particle F_h has unstable grid-scale mass modes in
        the interface (the droplet endpoint drifts)."""
        rv, rl = self.binodal()
        r = np.linspace(rv, rl, 4001)
        return max(0.0, -float(np.min(self.p(r) - self.omega(r))))

class DoubleWell(Model):
    """f = A (rho - rho_v)^2 (rho - rho_l)^2, closed forms for everything."""

    name = "doublewell"
    keys = ("A", "rho_v", "rho_l")
    domain = (-math.inf, math.inf)

    @property
    def A(self):
        return self.params["A"]

    @property
    def rho_v(self):
        return self.params["rho_v"]

    @property
    def rho_l(self):
        return self.params["rho_l"]

    def f(self, rho):
        return self.A * (rho - self.rho_v) ** 2 * (rho - self.rho_l) ** 2

    def df(self, rho):
        u, w = rho - self.rho_v, rho - self.rho_l
        return 2 * self.A * u * w * (u + w)

    def d2f(self, rho):
        u, w = rho - self.rho_v, rho - self.rho_l
        return 2 * self.A * (u * u + w * w + 4 * u * w)

    def etarho(self):
        return None  # the style's default: rho_v, rho_l

    def spinodal(self):
        c, h = 0.5 * (self.rho_v + self.rho_l), (self.rho_l - self.rho_v) / (2 * math.sqrt(3))
        return (c - h, c + h)

    def coexistence(self):
        return dict(rho_v=self.rho_v, rho_l=self.rho_l, mu=0.0, p=0.0)

    def tension(self, kappa):
        dr = self.rho_l - self.rho_v
        return math.sqrt(2 * kappa * self.A) * dr * dr * dr / 6

    def width(self, kappa):
        return math.sqrt(2 * kappa / self.A) / (self.rho_l - self.rho_v)


class VanDerWaals(Model):
    """f = kT rho ln(rho/(1 - b rho)) - a rho^2 on 0 < rho < 1/b."""

    name = "vdw"
    keys = ("kT_eos", "a", "b")

    def __init__(self, **params):
        super().__init__(**params)
        self.domain = (0.0, 1.0 / self.params["b"])

    @property
    def kT(self):
        return self.params["kT_eos"]

    @property
    def a(self):
        return self.params["a"]

    @property
    def b(self):
        return self.params["b"]

    def f(self, rho):
        return self.kT * rho * np.log(rho / (1 - self.b * rho)) - self.a * rho * rho

    def df(self, rho):
        br = 1 - self.b * rho
        return self.kT * (np.log(rho / br) + 1 / br) - 2 * self.a * rho

    def d2f(self, rho):
        return self.kT / (rho * (1 - self.b * rho) ** 2) - 2 * self.a

    def p(self, rho):
        return self.kT * rho / (1 - self.b * rho) - self.a * rho * rho

    @property
    def critical(self) -> tuple:
        """(rho_c, kT_c) = (1/(3b), 8a/(27b))."""
        return (1.0 / (3.0 * self.b), 8.0 * self.a / (27.0 * self.b))

    def _subcritical(self):
        rc, Tc = self.critical
        if not (self.kT < Tc * (1 - 1e-9)):
            raise ModelError(f"van der Waals: kT_eos = {self.kT!r} is not below the critical "
                             f"temperature 8a/(27b) = {Tc:.6g}: no liquid-vapor coexistence")
        return rc

    def spinodal(self):
        from scipy.optimize import brentq

        rc = self._subcritical()
        g = lambda r: self.d2f(r)  # noqa: E731  (> 0 outside, < 0 inside the spinodal)
        hi = 1.0 / self.b
        lo = brentq(g, rc * 1e-12, rc, xtol=1e-15 * rc, rtol=1e-15, maxiter=500)
        up = brentq(g, rc, hi * (1 - 1e-15), xtol=1e-15 * rc, rtol=1e-15, maxiter=500)
        return (lo, up)

    def coexistence(self):
        if self._coex is not None:
            return self._coex
        from scipy.optimize import brentq

        s1, s2 = self.spinodal()
        hi = 1.0 / self.b
        mu_lo, mu_hi = float(self.df(s2)), float(self.df(s1))  # the loop of mu(rho)

        def branches(mu):
            # vapor branch on (0, s1), liquid branch on (s2, 1/b): mu increasing on both
            rv = brentq(lambda r: self.df(r) - mu, _tiny_vapor(self, mu, s1), s1,
                        xtol=1e-16, rtol=1e-15, maxiter=500)
            rl = brentq(lambda r: self.df(r) - mu, s2, _dense_liquid(self, mu, s2, hi),
                        xtol=1e-16, rtol=1e-15, maxiter=500)
            return rv, rl

        def dp(mu):
            rv, rl = branches(mu)
            return float(self.p(rl) - self.p(rv))

        eps = 1e-12 * max(1.0, abs(mu_hi - mu_lo))
        mu = brentq(dp, mu_lo + eps, mu_hi - eps, xtol=1e-15, rtol=1e-15, maxiter=500)
        rv, rl = branches(mu)
        self._coex = dict(rho_v=float(rv), rho_l=float(rl), mu=float(mu), p=float(self.p(rv)))
        return self._coex


def _tiny_vapor(m, mu, s1):
    """A density on the vapor branch with df < mu (df -> -inf as rho -> 0)."""
    r = s1
    for _ in range(2000):
        r *= 0.5
        if m.df(r) < mu:
            return r
    raise ModelError("van der Waals: no vapor density found for the chemical potential")


def _dense_liquid(m, mu, s2, hi):
    """A density on the liquid branch with df > mu (df -> +inf as rho -> 1/b)."""
    gap = hi - s2
    for _ in range(2000):
        gap *= 0.5
        if m.df(hi - gap) > mu:
            return hi - gap
    raise ModelError("van der Waals: no liquid density found for the chemical potential")


MODELS = {"doublewell": DoubleWell, "vdw": VanDerWaals}
SCENE_KEYS = {name: cls.keys for name, cls in MODELS.items()}
FE_KEYS = {"doublewell": ("A", "rho_v", "rho_l"), "vdw": ("kT_eos", "a", "b")}  # order of fe args


def make(name: str, **params) -> Model:
    """The model ``name`` of the registry with its parameters."""
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown free-energy model {name!r} (known: {', '.join(MODELS)})") from None
    return cls(**params)


def from_fe(fe) -> Model:
    """Model of a ``PairSettings.fe`` tuple, e.g. ("doublewell", A, rho_v, rho_l) or
    ("vdw", kT, a, b)."""
    name = fe[0]
    keys = FE_KEYS.get(name)
    if keys is None:
        raise ValueError(f"unknown free-energy model {name!r} (known: {', '.join(MODELS)})")
    if len(fe) != 1 + len(keys):
        raise ValueError(f"fe {name} needs {len(keys)} values ({', '.join(keys)}), got {len(fe) - 1}")
    return make(name, **dict(zip(keys, fe[1:])))


def from_fluid(fluid) -> Model:
    """Model of a scene's ``[fluid]`` table (a :class:`pyworkflow.config.scene.Fluid`)."""
    name = fluid.model
    return make(name, **{k: getattr(fluid, k) for k in SCENE_KEYS[name]})


def eta_of(fluid, rho):
    """eta(rho) of the pair style: linear between (rho_v, eta_v) and (rho_l, eta_l),
    never below min(eta_v, eta_l) (viscosity)."""
    ev, el = fluid.eta
    e = ev + (el - ev) * (np.asarray(rho, dtype=float) - fluid.rho_v) / (fluid.rho_l - fluid.rho_v)
    return np.maximum(e, min(ev, el))
