"""``nnsos check``: re-check a saved ``result.json`` from scratch, through a code path separate from the run's.

Every identity of every certificate is rebuilt and proven by :func:`~nnsos.check.identity.check_identity` (no
:class:`~nnsos.sos.program.SOSProgram`, no :mod:`nnsos.sos.certificate`). Then the claimed Lyapunov function
(and region) must be the one the certificate proves (the ``binding`` check); the loop is rebuilt from
``data["source"]`` by the caller's ``rebuild`` (:func:`nnsos.sources.rebuild` for ``nnsos check``), every
certificate must be bound to it (:func:`~nnsos.check.binding.bind_certificate`: its constraint polynomials,
successor map and multiplied polynomials are those of this loop) and the true loop must lie in its sets
(:func:`~nnsos.check.graph.sample_graph`); and the loop is re-simulated with a fresh seed and searched for
violations (:mod:`nnsos.check.falsify`). The verdict is ``confirmed`` only when all of that passes.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from nnsos.check.binding import binding_failures, bind_to_loop, rebuild_sets
from nnsos.check.falsify import RebuiltProblem, Uncheckable, resimulate, state_function
from nnsos.check.identity import Unsound, check_identity, read_floats, read_gram, read_poly
from nnsos.errors import InputError
from nnsos.models.semialgebraic import SuccessorSets
from nnsos.poly.polynomial import Polynomial

LYAPUNOV_BLOCKS = ("P", "V")  # Gram block names of V in the global, local and sequential programs
REGION_BLOCKS = ("sigma_q",)  # Gram block name of the region polynomial of the sequential method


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


def _level_minus_v(node: dict) -> float | None:
    """``gamma`` when the ``sum`` node is the tree ``gamma - V`` (a constant and ``-1`` times the Lyapunov Gram leaf)."""
    terms = node.get("terms", [])
    if len(terms) != 2:
        return None
    consts = [t for t in terms if t.get("op") == "const"]
    minus = [t for t in terms if t.get("op") == "scale" and float(t.get("factor", 0.0)) == -1.0
             and t["term"].get("op") == "gram" and t["term"]["gram"].get("block") in LYAPUNOV_BLOCKS]
    if len(consts) != 1 or len(minus) != 1:
        return None
    c = read_poly(consts[0]["poly"], "gamma")
    return c.coefficient([0] * c.nvars) if c.nterms <= 1 and not c.exps.any() else None


def _binding(data: dict, certs: dict) -> dict:
    """Are the reported ``lyapunov`` and ``region`` the polynomials the certificate proves things about?

    ``V`` is the Gram leaf named ``P`` (global) or ``V`` (local, sequential). A region that is a sublevel set
    of ``V`` must have its level below the certified ``gamma``: the scalar ``gamma``, or the constant ``c`` of a
    fixed ``c - V`` (variant "fixed") or of one multiplied by a ``sigma_gamma*`` block (variant "bisection"),
    or of a tree ``gamma - V`` (``iqc``'s box identities ``c_k (gamma - V)``), the smallest found. Any other region must be the Gram leaf ``sigma_q`` (sequential; its level ``alpha``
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
                    basis, q = read_gram(node["gram"], len(cvars), f"certificate.{label}.{block}")
                    err = np.inf if want is None else (Polynomial.from_gram(basis, q) - want).max_abs_coef()
                    out[key] = bool(err <= 1e-8 * max(1.0, want.max_abs_coef() if want is not None else 0.0))
                    out["max_difference"] = max(out["max_difference"], float(err))
            if node.get("op") == "linear" and node.get("vars") == ["gamma"]:
                gammas.append(float(np.dot(read_floats(node["scale"], "gamma"), read_floats(node["values"], "gamma"))))
            elif node.get("op") == "sum" and (level := _level_minus_v(node)) is not None:
                gammas.append(level)  # the tree gamma - V with V the Lyapunov Gram leaf (iqc's c_k (gamma - V))
            elif node.get("op") in ("mul", "const") and v_c is not None:
                mult = node["op"] == "mul" and str(node["term"].get("gram", {}).get("block", "")).startswith("sigma_gamma")
                c = read_poly(node["poly"], "gamma - V") + v_c  # constant iff the node is gamma - V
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
        sets = rebuild_sets(loop, cert["loop"]) if isinstance(cert.get("loop"), dict) else None
        if sets is not None:
            base = sets.base if isinstance(sets, SuccessorSets) else sets
            cvars, lifting = list(sets.names), base.lifting_table()
        else:
            cvars, lifting = list(cert["vars"]), {}
        for key in ("lyapunov", "region"):
            if data.get(key) is not None:
                p = _in_cert_vars(Polynomial.from_dict(data[key]), list(data[key]["vars"]), cvars, lifting)
                claimed += [p] if p is not None else []
        try:  # the sets are built once, here, and bound with the certificate
            out[str(label)] = bind_to_loop(cert, loop, region, claimed, str(label), samples, seed, sets=sets)
        except (KeyError, TypeError, IndexError, AttributeError) as exc:
            raise InputError(f"result.json: certificate.{label}.loop: malformed entry ({type(exc).__name__}: "
                             f"{exc})") from None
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
    except Unsound as exc:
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
    reasons += binding_failures(out["loop_binding"])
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
