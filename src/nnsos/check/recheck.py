"""``nnsos check``: re-check a saved ``result.json`` from scratch, through a code path separate from the run's.

Nothing here uses :class:`~nnsos.sos.program.SOSProgram`, :class:`~nnsos.poly.affine.AffinePoly` or
:mod:`nnsos.sos.certificate`. From the ``certificate`` entry (:mod:`nnsos.check.serialize`) each identity
is rebuilt with plain :class:`~nnsos.poly.polynomial.Polynomial` arithmetic by a small evaluator over the
dictionaries, which also sums, per monomial, the magnitudes of all contributions and counts them (``K``), for
the rounding-error bound ``gamma_{K + 64} * |contributions|``. The soundness rule is the one of
:mod:`nnsos.sos.certificate`, re-implemented:

1. every Gram matrix inside an identity (``V``'s and the multipliers') must be symmetric and *proven* PSD,
   ``lambda_min(Q) - eig_err(Q) >= 0`` with ``eig_err(Q) = 2 s eps ||Q||_F`` (here and for remainders,
   ``lambda_min`` of the rows that are not identically zero: zero rows add nothing to ``nu^T Q nu``).
   Unlike the run's check, no lifting ``Q + t I`` is attempted: a multiplier that is not proven PSD makes
   its identity unsound. Decision values marked non-negative must be ``>= 0`` (no clipping either);
2. SOS identity ``p = nu^T Q nu``: the residual on monomials outside the remainder's Gram support must be
   within the rounding bound; inside, ``r = nu^T R nu`` (each coefficient plus its bound placed on one pair,
   diagonal preferred) and the identity is sound iff ``lambda_min(Q) - eig_err(Q) > ||R||_F``;
3. ``zero`` identities vanish up to the bound; ``nonneg`` scalars are at least the bound.

Then the claimed Lyapunov function (and region) must be the one the certificate proves (the ``binding`` check);
the loop is rebuilt from ``data["source"]`` by the caller's ``rebuild`` (:func:`nnsos.sources.rebuild` for
``nnsos check``), every certificate must be bound to it (:func:`~nnsos.check.binding.bind_certificate`: its
constraint polynomials, successor map and multiplied polynomials are those of this loop) and the true loop must
lie in its sets (:func:`~nnsos.check.binding.sample_graph`); and the loop is re-simulated with a fresh seed and
searched for violations (:mod:`nnsos.check.falsify`). The verdict is ``confirmed`` only when all of that passes.
"""
from __future__ import annotations

import numpy as np

from typing import Callable, Iterable

from nnsos.check.binding import bind_certificate, rebuild_sets, sample_graph
from nnsos.check.falsify import RebuiltProblem, Uncheckable, resimulate, state_function
from nnsos.errors import InputError
from nnsos.models.semialgebraic import SuccessorSets
from nnsos.poly.polynomial import Polynomial

EPS = float(np.finfo(float).eps)
DEPTH = 64  # rounding allowance per product chain, added to the number of contributions (as in the run's check)
LYAPUNOV_BLOCKS = ("P", "V")  # Gram block names of V in the global, local and sequential programs
REGION_BLOCKS = ("sigma_q",)  # Gram block name of the region polynomial of the sequential method


class _Unsound(Exception):
    """A number that makes an identity unsound (non-finite, asymmetric Gram, ...); not an input error."""


# ------------------------------------------------------------------------------------------- parsing
def _floats(value, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"result.json: {where}: expected numbers") from None
    if not np.all(np.isfinite(arr)):
        raise _Unsound(f"{where}: non-finite number")
    return arr


def _exps(value, nvars: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.int64).reshape(-1, nvars)
    except (TypeError, ValueError):
        raise InputError(f"result.json: {where}: expected rows of {nvars} non-negative integer exponents") from None
    if np.any(arr < 0):
        raise InputError(f"result.json: {where}: negative exponent")
    return arr


def _poly(d: dict, where: str) -> Polynomial:
    n = int(d["nvars"])
    return Polynomial.from_terms(_exps(d["exponents"], n, where), _floats(d["coefficients"], where), nvars=n)


def _gram_poly(basis: np.ndarray, q: np.ndarray) -> Polynomial:
    s, n = basis.shape
    return Polynomial.from_terms((basis[:, None, :] + basis[None, :, :]).reshape(s * s, n), q.ravel(), nvars=n)


def _gram(d: dict, nvars: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    basis = _exps(d["basis"], nvars, f"{where}.basis")
    q = _floats(d["Q"], f"{where}.Q")
    if q.shape != (basis.shape[0], basis.shape[0]):
        raise InputError(f"result.json: {where}.Q: expected shape {(basis.shape[0],) * 2}, got {q.shape}")
    asym = float(np.abs(q - q.T).max(initial=0.0))
    if asym > 0:
        raise _Unsound(f"{where}: Gram matrix is not symmetric (asymmetry {asym:.3g})")
    return basis, q


def _eig_err(q: np.ndarray) -> float:
    return 2.0 * q.shape[0] * EPS * float(np.linalg.norm(q))


def _live_min_eig(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Rows of ``q`` that are not identically zero, and the smallest eigenvalue of that principal sub-matrix
    (zero rows and columns add nothing to ``nu^T Q nu``; ``Q`` is PSD iff the rest is)."""
    live = np.flatnonzero(np.any(q != 0, axis=1))
    return live, float(np.linalg.eigvalsh(q[np.ix_(live, live)])[0]) if live.size else 0.0


def _ones(p: Polynomial) -> Polynomial:
    """Every coefficient replaced by 1 (for counting contributions)."""
    return Polynomial(p.exps, np.ones(p.nterms), check=False)


def _gamma(k: float) -> float:
    k = k + DEPTH
    return k * EPS / (1 - k * EPS)


# ------------------------------------------------------------------------------------------- evaluator
def _triple(polys: Iterable[Polynomial]) -> tuple[Polynomial, Polynomial, Polynomial]:
    """The (value, magnitudes, counts) triple from an iterable of exactly three polynomials."""
    v, m, k = polys
    return v, m, k


class _Evaluator:
    """Rebuilds one identity as (value, magnitudes, counts) polynomials; records Gram leaves and signs."""

    def __init__(self, nvars: int, where: str) -> None:
        self.nvars, self.where = nvars, where
        self.grams: list[tuple[str, np.ndarray, np.ndarray]] = []
        self.negative_values: list[str] = []

    def run(self, node: dict) -> tuple[Polynomial, Polynomial, Polynomial]:
        op = node["op"]
        if op == "const":
            p = _poly(node["poly"], f"{self.where}.const")
            return p, p.abs_coefs(), _ones(p)
        if op == "linear":
            basis = _exps(node["exponents"], self.nvars, f"{self.where}.linear")
            scale, vals = _floats(node["scale"], self.where), _floats(node["values"], self.where)
            nonneg = np.asarray(node["nonneg"], dtype=bool)
            if np.any(vals[nonneg] < 0):
                self.negative_values.append(f"{','.join(node.get('vars', []))} = {vals[nonneg].min():.3g}")
            c = scale * vals
            return _triple(Polynomial.from_terms(basis, v, nvars=self.nvars) for v in (c, np.abs(c), (c != 0) * 1.0))
        if op == "gram":
            g = node["gram"]
            basis, q = _gram(g, self.nvars, f"{self.where}.gram[{g.get('block')}]")
            self.grams.append((str(g.get("block")), basis, q))
            return _gram_poly(basis, q), _gram_poly(basis, np.abs(q)), _gram_poly(basis, (q != 0) * 1.0)
        if op == "sum":
            out = [Polynomial.zero(self.nvars)] * 3
            for t in node["terms"]:
                out = [a + b for a, b in zip(out, self.run(t))]
            return _triple(out)
        if op == "scale":
            f = float(_floats(node["factor"], self.where))
            v, m, k = self.run(node["term"])
            return v * f, m * abs(f), k * float(f != 0)
        if op == "mul":
            p = _poly(node["poly"], f"{self.where}.mul")
            v, m, k = self.run(node["term"])
            return v * p, m * p.abs_coefs(), k * _ones(p)
        if op == "product":  # a fixed factor times a term: both trees are rebuilt, their grams checked
            (v1, m1, k1), (v2, m2, k2) = self.run(node["factor"]), self.run(node["term"])
            return v1 * v2, m1 * m2, k1 * k2
        if op == "compose":
            subs = [_poly(s, f"{self.where}.compose") for s in node["subs"]]
            v, m, k = self.run(node["term"])
            return v.compose(subs), m.compose([s.abs_coefs() for s in subs]), k.compose([_ones(s) for s in subs])
        if op == "functional":  # sum_k w_k * (coefficient of z^{e_k} in term), a constant
            v, m, k = self.run(node["term"])
            exps = _exps(node["exponents"], v.nvars, f"{self.where}.functional")
            w = _floats(node["weights"], f"{self.where}.functional")
            sums = [float(np.dot(ww, [p.coefficient(e) for e in exps])) for p, ww in ((v, w), (m, np.abs(w)), (k, w != 0))]
            return _triple(Polynomial.constant(self.nvars, c) for c in sums)
        raise InputError(f"result.json: {self.where}: unknown expression node {op!r}")


def _coef_map(p: Polynomial) -> dict[tuple, float]:
    return {tuple(int(k) for k in e): float(c) for e, c in zip(p.exps, p.coefs)}


def _residual_norm(basis: np.ndarray, mags: dict[tuple, float]) -> float:
    """``||R||_F`` for ``R`` placing each magnitude on one basis pair (diagonal first, else split in two)."""
    s = basis.shape[0]
    place: dict[tuple, tuple[int, int]] = {}
    for i in range(s):
        place.setdefault(tuple(int(k) for k in 2 * basis[i]), (i, i))
    for i in range(s):
        for j in range(i + 1, s):
            place.setdefault(tuple(int(k) for k in basis[i] + basis[j]), (i, j))
    r = np.zeros((s, s))
    for mono, m in mags.items():
        i, j = place[mono]
        if i == j:
            r[i, i] += m
        else:
            r[i, j] += m / 2
            r[j, i] += m / 2
    return float(np.linalg.norm(r))


def check_identity(con: dict, nvars: int, label: str) -> dict:
    """Re-check one serialized constraint; returns residual_max, gram_min_eig, margin_needed, sound, reason."""
    name = str(con.get("name"))
    out = {"certificate": label, "name": name, "kind": con.get("kind"), "sound": False, "residual_max": None,
           "rounding_bound": None, "gram_min_eig": None, "margin_needed": None, "multiplier_min_eig": None,
           "reason": ""}
    where = f"certificate.{label}.{name}"
    try:
        ev = _Evaluator(nvars, where)
        value, mag, count = ev.run(con["expr"])
        problems = list(f"decision value {v} must be non-negative" for v in ev.negative_values)
        for block, _, q in ev.grams:
            live, lam = _live_min_eig(q)
            out["multiplier_min_eig"] = lam if out["multiplier_min_eig"] is None else min(out["multiplier_min_eig"], lam)
            if live.size and lam - _eig_err(q) < 0:
                problems.append(f"Gram matrix {block} is not proven PSD (min eigenvalue {lam:.3g}; no lifting is tried)")
        if con["kind"] == "sos":
            basis, q = _gram(con["remainder"], nvars, f"{where}.remainder")
            value, mag = value - _gram_poly(basis, q), mag + _gram_poly(basis, np.abs(q))
            count = count + _gram_poly(basis, (q != 0) * 1.0)
        counts = _coef_map(count)
        eta = 2.0 ** -1074  # products below the normal range have an absolute, not a relative, error
        resid = _coef_map(value)
        bound = {e: _gamma(counts.get(e, 0.0)) * c + (counts.get(e, 0.0) + 1) * DEPTH * eta
                 for e, c in _coef_map(mag).items()}
        out["residual_max"] = max((abs(c) for c in resid.values()), default=0.0)
        out["rounding_bound"] = max(bound.values(), default=0.0)
        if any(e not in bound for e in resid):
            problems.append("residual on a monomial without contributions")
        elif con["kind"] == "sos":
            live, lam = _live_min_eig(q)  # the margin lives on the rows of the remainder that are not zero
            support = {tuple(int(k) for k in bi + bj) for bi in basis[live] for bj in basis[live]}
            outside = max((abs(resid.get(e, 0.0)) - b for e, b in bound.items() if e not in support), default=-1.0)
            need = _residual_norm(basis[live], {e: abs(resid.get(e, 0.0)) + b for e, b in bound.items() if e in support})
            out.update(gram_min_eig=lam, margin_needed=need + _eig_err(q))
            if outside > 0:
                problems.append("residual outside the Gram support of the remainder exceeds the rounding bound")
            elif not lam - _eig_err(q) > need:
                problems.append(f"remainder min eigenvalue {lam:.3g} does not cover the residual bound "
                                f"{need + _eig_err(q):.3g}")
        elif con["kind"] == "zero":
            if any(abs(c) > bound[e] for e, c in resid.items()):
                problems.append("identity residual exceeds the rounding bound")
        elif con["kind"] == "nonneg":
            zero = (0,) * nvars
            off = any(e != zero and abs(c) > bound[e] for e, c in resid.items())
            if off or resid.get(zero, 0.0) < bound.get(zero, 0.0):
                problems.append(f"scalar inequality not proven (value {resid.get(zero, 0.0):.3g})")
        else:
            raise InputError(f"result.json: {where}: unknown constraint kind {con['kind']!r}")
        out["sound"], out["reason"] = not problems, "; ".join(problems)
    except _Unsound as exc:
        out["reason"] = str(exc)
    except InputError:
        raise
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as exc:
        raise InputError(f"result.json: {where}: malformed entry ({type(exc).__name__}: {exc})") from None
    return out


# ------------------------------------------------------------------------------------------- binding
def _nodes(cert: dict):
    """Every node of every constraint tree of one certificate (iterative walk)."""
    stack = [con["expr"] for con in cert["constraints"]]
    while stack:
        node = stack.pop()
        stack.extend(node.get("terms", []) + ([node["term"]] if "term" in node else []))
        yield node


def _in_cert_vars(p: Polynomial, names: list[str], cvars: list[str], lifting: dict) -> Polynomial | None:
    """``p`` (original coordinates) in a certificate's shifted variables ``d<name> = name - equilibrium``."""
    subs = []
    for nm in names:
        if nm in cvars:
            subs.append(Polynomial.variable(len(cvars), cvars.index(nm)))
        elif f"d{nm}" in cvars and nm in lifting:
            shift = float(lifting[nm]["equilibrium_value"])
            subs.append(Polynomial.variable(len(cvars), cvars.index(f"d{nm}")) + shift)
        else:
            return None
    return p.compose(subs) if subs else None


def _binding(data: dict, certs: dict) -> dict:
    """Are the reported ``lyapunov`` and ``region`` the polynomials the certificate proves things about?

    ``V`` is the Gram leaf named ``P`` (global) or ``V`` (local, sequential). A region that is a sublevel set
    of ``V`` must have its level below the certified ``gamma``: the scalar ``gamma``, or the constant ``c`` of a
    fixed ``c - V`` (variant "fixed") or of one multiplied by a ``sigma_gamma*`` block (variant "bisection"),
    the smallest found. Any other region must be the Gram leaf ``sigma_q`` (sequential; its level ``alpha``
    is a constant of the identities and is not bound here).
    Parts that cannot be located are reported as not checked (``"lyapunov"``, ``"region"``, ``"level"``:
    ``None``); ``checked`` is true when everything claimed was bound.
    """
    lyap, names = Polynomial.from_dict(data["lyapunov"]), list(data["lyapunov"]["vars"])
    region = Polynomial.from_dict(data["region"]) if data.get("region") is not None else None
    lifting = data.get("lifting") or {}
    same_region = region is not None and list(data["region"]["vars"]) == names and (region - lyap).max_abs_coef() <= (
        1e-12 * max(1.0, lyap.max_abs_coef()))
    out: dict = {"lyapunov": None, "region": None, "level": None, "gamma": None, "max_difference": 0.0}
    gammas: list[float] = []
    for label, cert in certs.items():
        cvars = list(cert["vars"])
        v_c = _in_cert_vars(lyap, names, cvars, lifting)
        r_c = None if region is None else _in_cert_vars(region, list(data["region"]["vars"]), cvars, lifting)
        for node in _nodes(cert):
            block = node.get("gram", {}).get("block") if node.get("op") == "gram" else None
            for key, want, blocks in (("lyapunov", v_c, LYAPUNOV_BLOCKS), ("region", r_c, REGION_BLOCKS)):
                if block in blocks and out[key] is None:
                    basis, q = _gram(node["gram"], len(cvars), f"certificate.{label}.{block}")
                    err = np.inf if want is None else (_gram_poly(basis, q) - want).max_abs_coef()
                    out[key] = bool(err <= 1e-8 * max(1.0, want.max_abs_coef() if want is not None else 0.0))
                    out["max_difference"] = max(out["max_difference"], float(err))
            if node.get("op") == "linear" and node.get("vars") == ["gamma"]:
                gammas.append(float(np.dot(_floats(node["scale"], "gamma"), _floats(node["values"], "gamma"))))
            elif node.get("op") in ("mul", "const") and v_c is not None:
                mult = node["op"] == "mul" and str(node["term"].get("gram", {}).get("block", "")).startswith("sigma_gamma")
                c = _poly(node["poly"], "gamma - V") + v_c  # constant iff the node is gamma - V
                if c.nterms == 0 or (c.nterms == 1 and not c.exps.any()):
                    gammas.append(c.coefficient([0] * c.nvars))
                elif mult:
                    gammas.append(-np.inf)  # sigma_gamma multiplies something other than gamma - V
    reasons = []
    if out["lyapunov"] is False:
        reasons.append("the reported lyapunov polynomial is not the certified V")
    if same_region:
        out["region"], out["gamma"] = out["lyapunov"], min(gammas) if gammas else None
        level = float(data["region"]["level"])
        out["level"] = None if out["gamma"] is None else bool(level <= out["gamma"] + 1e-9 * max(1.0, abs(out["gamma"])))
        if out["level"] is False:
            reasons.append(f"the region level {level:.6g} exceeds the certified gamma {out['gamma']:.6g}")
    elif out["region"] is False:
        reasons.append("the reported region polynomial is not the certified sigma_q")
    out["ok"], out["reason"] = not reasons, "; ".join(reasons)
    out["checked"] = out["lyapunov"] is not None and (region is None or None not in (out["region"], out["level"]))
    return out


def _loop_binding(data: dict, certs: dict, loop, region: list[Polynomial], samples: int, seed: int) -> dict:
    """Bind every certificate to the rebuilt loop and sample the true graph into its sets (per label)."""
    out: dict = {}
    for label, cert in certs.items():
        claimed = []
        if isinstance(cert.get("loop"), dict):
            sets = rebuild_sets(loop, cert["loop"])
            base = sets.base if isinstance(sets, SuccessorSets) else sets
            cvars, lifting = list(sets.names), base.lifting_table()
        else:
            cvars, lifting = list(cert["vars"]), {}
        for key in ("lyapunov", "region"):
            if data.get(key) is not None:
                p = _in_cert_vars(Polynomial.from_dict(data[key]), list(data[key]["vars"]), cvars, lifting)
                claimed += [p] if p is not None else []
        try:
            binding = bind_certificate(cert, loop, region=region, claimed=claimed, label=str(label))
            graph = sample_graph(cert, loop, max(samples, 10_000), seed=seed) if "loop" in cert else None
        except (KeyError, TypeError, IndexError, AttributeError) as exc:
            raise InputError(f"result.json: certificate.{label}.loop: malformed entry ({type(exc).__name__}: "
                             f"{exc})") from None
        out[str(label)] = {"binding": binding, "graph": graph}
    return out


# ------------------------------------------------------------------------------------------- driver
def _certificates(data: dict) -> dict:
    certs = data.get("certificate")
    if not isinstance(certs, dict) or not certs:
        raise InputError("result.json: a certified result needs a non-empty 'certificate' entry")
    for label, cert in certs.items():
        if (not isinstance(cert, dict) or not isinstance(cert.get("constraints"), list)
                or not isinstance(cert.get("vars"), list) or cert.get("nvars") != len(cert["vars"])):
            raise InputError(f"result.json: certificate.{label}: expected {{vars, nvars, constraints}}")
    return certs


def recheck(data: dict, samples: int = 20_000, seed: int = 20_251_212, starts: int = 20, *,
            rebuild: Callable[[object], RebuiltProblem]) -> dict:
    """Re-check a loaded ``result.json`` from scratch (see the module docstring).

    Parameters
    ----------
    data
        The parsed ``result.json``.
    rebuild
        Turns ``data["source"]`` into the problem (its ``loop``, ``box``, ``region``, ``settings``), raising
        :class:`~nnsos.errors.InputError` when it cannot (:func:`nnsos.sources.rebuild`).
    samples
        Initial states for the re-simulation and, separately, dense samples for the falsification.
    seed
        Random seed (deliberately not the run's seed 0).
    starts
        Local minimisations of the margin, started from the worst samples.

    Returns
    -------
    dict
        ``identities`` (per identity: residual_max, gram_min_eig, margin_needed, sound, reason), ``sound``,
        ``binding``, ``loop_binding`` (per certificate: the :func:`~nnsos.check.binding.bind_certificate` and
        :func:`~nnsos.check.binding.sample_graph` reports), ``simulation``, ``falsification``, ``verdict``
        (``"confirmed"`` or ``"rejected"``) and ``reason``.

    Raises
    ------
    InputError
        ``data`` is not a result, its certificate is malformed, or its source cannot be rebuilt.
    """
    if not isinstance(data, dict) or not isinstance(data.get("verdict"), str):
        raise InputError("result.json: expected a mapping with a 'verdict' entry")
    out = {"problem": data.get("problem"), "claimed": data["verdict"], "method": data.get("method"),
           "identities": [], "sound": False, "binding": None, "loop_binding": None, "simulation": None,
           "falsification": None}
    if data["verdict"] not in ("GAS", "LAS"):
        return {**out, "verdict": "rejected", "reason": f"nothing to check: verdict {data['verdict']}"}
    certs = _certificates(data)
    for label, cert in certs.items():
        out["identities"] += [check_identity(con, int(cert["nvars"]), str(label)) for con in cert["constraints"]]
    out["sound"] = bool(out["identities"]) and all(i["sound"] for i in out["identities"])
    local = data["verdict"] == "LAS"
    try:
        v = Polynomial.from_dict(data["lyapunov"])
        region = Polynomial.from_dict(data["region"]) if local else None
        level = float(data["region"]["level"]) if local else 0.0
        out["binding"] = _binding(data, certs)
    except _Unsound as exc:
        out["binding"] = {"checked": True, "ok": False, "reason": f"cannot bind V to the certificate: {exc}"}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"result.json: malformed lyapunov/region entry ({type(exc).__name__}: {exc})") from None
    problem = rebuild(data.get("source"))
    reasons = []
    if not out["sound"]:
        bad = [f"{i['certificate']}.{i['name']}: {i['reason']}" for i in out["identities"] if not i["sound"]]
        reasons.append("certificate not proven: " + "; ".join(bad[:3]))
    if not out["binding"]["ok"]:
        reasons.append(out["binding"]["reason"])
    out["loop_binding"] = _loop_binding(data, certs, problem.loop, list(problem.region), samples, seed)
    for label, rep in out["loop_binding"].items():
        reasons += [f"{label}: {part['reason']}" for part in rep.values() if part is not None and not part["ok"]]
    try:
        v_fn = state_function(v, data["lyapunov"]["vars"], problem.loop)
        region_fn = None if region is None else state_function(region, data["region"]["vars"], problem.loop)
        method = str(data.get("method", "local" if local else "global"))
        options = data.get("options")
        recorded: dict = options if isinstance(options, dict) else {}
        steps = int(recorded.get("steps", problem.settings.for_method(method).steps))  # the run's own steps
        sim, fal, found = resimulate(problem, v_fn, region_fn, level, steps, samples, seed, starts)
    except Uncheckable as exc:
        return {**out, "verdict": "rejected", "reason": "; ".join(reasons + [str(exc)])}
    out["simulation"], out["falsification"] = sim, fal
    if reasons + found:
        return {**out, "verdict": "rejected", "reason": "; ".join(reasons + found)}
    return {**out, "verdict": "confirmed",
            "reason": (f"all {len(out['identities'])} identities proven independently, V and region "
                       f"{'match the certificate' if out['binding']['checked'] else 'not fully bound to it'}, "
                       f"certificates bound to the rebuilt loop, "
                       f"re-simulation ({sim['n_samples']} "
                       f"samples) and falsification (worst margin {fal['worst_margin']:.3g}) clean")}
