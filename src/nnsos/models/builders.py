"""Builders that bring plants and controllers into neuron form (:class:`~nnsos.models.loop.NeuralLoop`).

Controllers are :class:`~nnsos.models.networks.FeedForward` networks (hidden layers, then the affine output
layer ``layers[-1]``).

* :func:`feedforward_loop` -- ``x+ = f(x, u)`` polynomial, ``u = phi(x)`` a feedforward network
  (``eq:OverallFFNeuralNet``), optional input saturation (one saturation neuron, or the paper's pair of ReLU
  neurons ``sat(u) = relu(u + 1) - relu(u - 1) - 1``);
* :func:`backward_euler_loop` -- ``x+ = x + Ts (A x+ + B u+ + E psi(H x+))``, ``u+ = phi(x+)``: the implicit
  plant folded into an implicit network with identity neurons for ``x+``, as the paper does for the
  mass-spring-damper;
* :func:`ren_loop` -- a REN controller (``eq:RENdescription``) by state augmentation ``[x, x_phi]``.

Plants with smooth nonlinearities (:class:`~nnsos.models.plant.PlantExpressions`, ``x+ = f(x, u, s)`` with
lifts ``s_k = function_k(arg_k)``) enter :func:`feedforward_loop` and :func:`ren_loop` through ``lifts`` and
``relations``: each lift becomes a neuron ``p<k>_<function>``, appended after the controller's, whose
pre-activation is ``arg_k`` with ``u`` written through the controller's output (affine in the state and its
neurons); :func:`plant_loop` is the shorthand for a :class:`PlantExpressions`.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nnsos.errors import DimensionError, InputError, expect_shape
from nnsos.models.activations import Activation, Identity, ReLU, Saturation, make_activation
from nnsos.models.loop import NeuralLoop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.plant import PlantExpressions, PlantLift
from nnsos.poly.polynomial import Polynomial


def validate_controller(net: FeedForward, n_in: int) -> None:
    """The controller's input dimension must match the state (its layer shapes are checked on construction)."""
    if net.n_inputs != n_in:
        raise DimensionError(f"controller: first layer W expects {net.n_inputs} inputs, the plant has {n_in} states")


class _NeuronTable:
    """Accumulates neurons with pre-activations affine in the state and earlier neurons."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.rows_c: list[np.ndarray] = []
        self.rows_d: list[dict[int, float]] = []
        self.bias: list[float] = []
        self.acts: list[Activation] = []
        self.names: list[str] = []

    def add(self, c: np.ndarray, d: dict[int, float], b: float, act: Activation, name: str) -> int:
        self.rows_c.append(np.asarray(c, dtype=float))
        self.rows_d.append(d)
        self.bias.append(float(b))
        self.acts.append(act)
        self.names.append(name)
        return len(self.acts) - 1

    def add_layer(self, inputs_c: np.ndarray | None, inputs_w: list[int] | None, layer: Layer, prefix: str) -> list[int]:
        """Neurons ``phi(W z + b)`` where ``z`` is the state (``inputs_w is None``) or the neurons ``inputs_w``."""
        out = []
        for k in range(layer.W.shape[0]):
            if inputs_w is None:
                c, d = layer.W[k] @ inputs_c, {}
            else:
                c, d = np.zeros(self.n), {j: float(layer.W[k, i]) for i, j in enumerate(inputs_w) if layer.W[k, i]}
            out.append(self.add(c, d, layer.b[k], layer.activations[k], f"{prefix}{k + 1}"))
        return out

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = len(self.acts)
        c = np.array(self.rows_c).reshape(m, self.n)
        d = np.zeros((m, m))
        for i, row in enumerate(self.rows_d):
            for j, val in row.items():
                d[i, j] += val
        return c, d, np.array(self.bias)


def _controller_neurons(table: _NeuronTable, ctrl: FeedForward, inputs_c: np.ndarray | None, inputs_w: list[int] | None
                        ) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Add the hidden layers; return the last layer's neuron indices and the output map (W_out, b_out)."""
    last_w = inputs_w
    for i, lay in enumerate(ctrl.layers[:-1]):
        last_w = table.add_layer(inputs_c, None if (i == 0 and inputs_w is None) else last_w, lay, f"l{i + 1}_")
    out = ctrl.layers[-1]
    return last_w or [], np.asarray(out.W, dtype=float), np.asarray(out.b, dtype=float)


def _output_polys(nz: int, table: _NeuronTable, last: list[int], w_out: np.ndarray, b_out: np.ndarray,
                  state_direct: np.ndarray | None, n: int) -> list[Polynomial]:
    """``u_j`` as polynomials in ``[x, w]`` (``state_direct`` for a controller without hidden layers)."""
    zv = Polynomial.variables(nz)
    us = []
    for j in range(w_out.shape[0]):
        p = Polynomial.constant(nz, float(b_out[j]))
        if last:
            for k, idx in enumerate(last):
                p = p + zv[n + idx] * float(w_out[j, k])
        elif state_direct is not None:
            for k in range(state_direct.shape[1]):
                p = p + zv[k] * float((w_out @ state_direct)[j, k])
        us.append(p)
    return us


def _check_plant(plant: list[Polynomial], n: int, p: int, lifts: Sequence[PlantLift],
                 relations: Sequence[Polynomial]) -> None:
    """Every plant polynomial, lift argument and relation is in ``[x, u, s]``: ``n + p + len(lifts)`` variables."""
    nv = n + p + len(lifts)
    what = "[x, u, s]" if lifts else "[x, u]"
    entries = ([(f"plant.dynamics[{i}]", f) for i, f in enumerate(plant)]
               + [(f"plant lift {k + 1} ({lift.text})", lift.arg) for k, lift in enumerate(lifts)]
               + [(f"plant relation {k + 1}", r) for k, r in enumerate(relations)])
    for entry, f in entries:
        if f.nvars != nv:
            raise DimensionError(f"{entry}: expected a polynomial in {nv} variables {what}, got {f.nvars}")


def _plant_neurons(lifts: Sequence[PlantLift], head: list[Polynomial], first: int, n_state: int
                   ) -> tuple[list[tuple[np.ndarray, np.ndarray, float, Activation, str]], list[Polynomial]]:
    """The lifts as neurons ``first, first + 1, ...`` of a loop whose state has ``n_state`` entries.

    ``head`` holds ``[x, u]`` as polynomials in ``[state, w]`` (all neurons, lifts included); returns, per lift,
    the pre-activation's state row, neuron row, bias, the activation and the name, and the substitution
    ``[x, u, s]`` that brings the plant's polynomials into ``[state, w]``.
    """
    nz = head[0].nvars
    zv = Polynomial.variables(nz)
    subs = list(head) + zv[n_state + first: n_state + first + len(lifts)]
    rows = []
    for k, lift in enumerate(lifts):
        pre = lift.arg.compose(subs)
        lin = np.zeros(nz)
        for e, c in zip(pre.exps, pre.coefs):
            if e.sum():
                lin[int(e.argmax())] = c
        try:
            act = make_activation(lift.activation_spec())
        except InputError as exc:
            raise InputError(f"plant lift {k + 1} ({lift.text}): {exc}") from None
        rows.append((lin[:n_state], lin[n_state:], pre.coefficient([0] * nz), act, f"p{k + 1}_{lift.function}"))
    return rows, subs


def feedforward_loop(plant: list[Polynomial], controller: FeedForward, state_names: list[str] | None = None,
                     saturation: tuple[float, float] | None = None, saturation_form: str = "neuron",
                     name: str = "loop", lifts: Sequence[PlantLift] = (), relations: Sequence[Polynomial] = ()
                     ) -> NeuralLoop:
    """``x+ = f(x, sat(phi(x)))`` in neuron form.

    Parameters
    ----------
    plant
        ``n`` polynomials in ``n + p`` variables ``[x, u]`` (``[x, u, s]`` with ``lifts``).
    controller
        The feedforward network, input ``x`` (``n``), output ``u`` (``p``).
    saturation
        ``(lo, hi)`` input saturation, or ``None``.
    saturation_form
        ``"neuron"`` (one saturation neuron per input) or ``"relu_pair"`` (two ReLU neurons per input).
    lifts, relations
        The plant's lifting variables ``s`` (:class:`~nnsos.models.plant.PlantLift`), each one neuron after the
        controller's and saturation's, and equalities in ``[x, u, s]`` that hold exactly (stored, in ``[x, w]``,
        as the loop's ``relations``).
    """
    n = len(plant)
    p = controller.n_outputs
    validate_controller(controller, n)
    _check_plant(plant, n, p, lifts, relations)
    table = _NeuronTable(n)
    last, w_out, b_out = _controller_neurons(table, controller, np.eye(n), None)
    if saturation is not None:
        lo, hi = saturation
        if not lo < hi:
            raise InputError(f"plant.input_saturation: expected lo < hi, got {lo}, {hi}")
        sat_out = []
        for j in range(p):
            d = {idx: float(w_out[j, k]) for k, idx in enumerate(last)}
            c = np.zeros(n) if last else w_out[j]
            if saturation_form == "neuron":
                sat_out.append([table.add(c, d, b_out[j], Saturation(lo, hi), f"sat{j + 1}")])
            elif saturation_form == "relu_pair":
                a = table.add(c, d, b_out[j] - lo, ReLU(), f"sat{j + 1}_lo")
                bb = table.add(c, d, b_out[j] - hi, ReLU(), f"sat{j + 1}_hi")
                sat_out.append([a, bb])
            else:
                raise InputError(f"saturation_form: expected 'neuron' or 'relu_pair', got {saturation_form!r}")
    first = len(table.acts)
    nz = n + first + len(lifts)
    zv = Polynomial.variables(nz)
    if saturation is None:
        us = _output_polys(nz, table, last, w_out, b_out, np.eye(n), n)
    elif saturation_form == "neuron":
        us = [zv[n + idx[0]] for idx in sat_out]
    else:
        us = [zv[n + a] - zv[n + bb] + float(saturation[0]) for a, bb in sat_out]
    rows, subs = _plant_neurons(lifts, list(zv[:n]) + us, first, n)
    for row_c, row_d, const, act, label in rows:
        table.add(row_c, {j: float(v) for j, v in enumerate(row_d) if v}, const, act, label)
    c_mat, d_mat, bias = table.matrices()
    return NeuralLoop(c_mat, d_mat, bias, table.acts, [f.compose(subs) for f in plant], state_names or [],
                      table.names, name=name, relations=[r.compose(subs) for r in relations])


def plant_loop(plant: PlantExpressions, controller: FeedForward, saturation: tuple[float, float] | None = None,
               saturation_form: str = "neuron", name: str = "loop") -> NeuralLoop:
    """:func:`feedforward_loop` for plant dynamics in lifted form (:func:`nnsos.io.expressions.parse_plant`)."""
    return feedforward_loop(plant.polys, controller, plant.states or None, saturation, saturation_form, name,
                            plant.lifts, plant.relations)


def backward_euler_loop(a: np.ndarray, b: np.ndarray, ts: float, controller: FeedForward,
                        nonlinearities: list[tuple[Activation, np.ndarray, np.ndarray]] | None = None,
                        state_names: list[str] | None = None, name: str = "loop") -> NeuralLoop:
    """``x+ = x + Ts (A x+ + B u+ + sum_k e_k psi_k(h_k . x+))`` with ``u+ = phi(x+)`` (implicit network).

    Neurons: ``n`` identity neurons for ``x+``, one per nonlinearity ``(psi_k, h_k, e_k)``, then the
    controller's hidden layers fed by the identity neurons. ``F(x, w) = w_{x+}``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0]
    b = np.asarray(b, dtype=float).reshape(n, -1)
    expect_shape("plant.A", a.shape, (n, n))
    validate_controller(controller, n)
    table = _NeuronTable(n)
    xp = [table.add(np.eye(n)[i], {}, 0.0, Identity(), f"x{i + 1}p") for i in range(n)]
    nl_idx = []
    for k, (act, h, _) in enumerate(nonlinearities or []):
        h = np.asarray(h, dtype=float).reshape(n)
        nl_idx.append(table.add(np.zeros(n), {xp[j]: float(h[j]) for j in range(n) if h[j]}, 0.0, act, f"psi{k + 1}"))
    last, w_out, b_out = _controller_neurons(table, controller, None, xp)
    for i in range(n):
        d = table.rows_d[xp[i]]
        for j in range(n):
            if a[i, j]:
                d[xp[j]] = d.get(xp[j], 0.0) + ts * a[i, j]
        gain = ts * b[i] @ w_out  # effect of the controller's last hidden layer
        for k, idx in enumerate(last):
            if gain[k]:
                d[idx] = d.get(idx, 0.0) + float(gain[k])
        if not last:
            for j in range(n):
                d[xp[j]] = d.get(xp[j], 0.0) + float((ts * b[i] @ w_out)[j])
        for k, (_, _, e) in enumerate(nonlinearities or []):
            e = np.asarray(e, dtype=float).reshape(n)
            if e[i]:
                d[nl_idx[k]] = d.get(nl_idx[k], 0.0) + ts * float(e[i])
        table.bias[xp[i]] = float(ts * b[i] @ b_out)
    c_mat, d_mat, bias = table.matrices()
    nz = n + len(table.acts)
    zv = Polynomial.variables(nz)
    return NeuralLoop(c_mat, d_mat, bias, table.acts, [zv[n + xp[i]] for i in range(n)], state_names or [],
                      table.names, name=name)


def ren_loop(plant: list[Polynomial], mats: dict[str, np.ndarray], activations: list[Activation],
             state_names: list[str] | None = None, name: str = "loop", lifts: Sequence[PlantLift] = (),
             relations: Sequence[Polynomial] = ()) -> NeuralLoop:
    """Plant ``x+ = f(x, u)`` with a REN controller (``eq:RENdescription``), augmented state ``[x, x_phi]``.

    ``mats`` holds ``A, B1, B2, C1, D11, D12, C2, D21, D22`` and optionally ``b_x, b_v, b_u``. ``lifts`` and
    ``relations`` as in :func:`feedforward_loop` (the lift neurons come after the REN's); they need an explicit
    REN (``D11`` strictly lower triangular), whose forward pass the lift neurons then extend.
    """
    n = len(plant)
    a = np.atleast_2d(np.asarray(mats["A"], dtype=float))
    nphi, nw = a.shape[0], len(activations)
    get = lambda k, shape: np.asarray(mats.get(k, np.zeros(shape)), dtype=float).reshape(shape)  # noqa: E731
    b1, b2 = get("B1", (nphi, nw)), get("B2", (nphi, n))
    c1, d11, d12 = get("C1", (nw, nphi)), get("D11", (nw, nw)), get("D12", (nw, n))
    p = plant[0].nvars - n - len(lifts)
    _check_plant(plant, n, p, lifts, relations)
    if lifts and np.any(np.triu(d11)):
        raise InputError("plant.dynamics: functions of the plant (lifted as neurons) need an explicit REN "
                         "controller (controller.matrices.D11 strictly lower triangular)")
    c2, d21, d22 = get("C2", (p, nphi)), get("D21", (p, nw)), get("D22", (p, n))
    bx, bv, bu = get("b_x", (nphi,)), get("b_v", (nw,)), get("b_u", (p,))
    ntot = n + nphi
    nz = ntot + nw + len(lifts)
    zv = Polynomial.variables(nz)
    x, xphi, w = zv[:n], zv[n:ntot], zv[ntot:ntot + nw]

    def affine(row_x: np.ndarray, row_phi: np.ndarray, row_w: np.ndarray, const: float) -> Polynomial:
        out = Polynomial.constant(nz, const)
        for vec, vars_ in ((row_x, x), (row_phi, xphi), (row_w, w)):
            for k, coef in enumerate(vec):
                if coef:
                    out = out + vars_[k] * float(coef)
        return out

    u = [affine(d22[j], c2[j], d21[j], bu[j]) for j in range(p)]
    rows, subs = _plant_neurons(lifts, list(x) + u, nw, ntot)
    F = [f.compose(subs) for f in plant]
    F += [affine(b2[i], a[i], b1[i], bx[i]) for i in range(nphi)]
    names = (state_names or [f"x{i + 1}" for i in range(n)]) + [f"xphi{i + 1}" for i in range(nphi)]
    c_mat = np.vstack([np.hstack([d12, c1])] + [r[0] for r in rows])
    d_mat = np.zeros((nw + len(rows),) * 2)
    d_mat[:nw, :nw] = d11
    for k, r in enumerate(rows):
        d_mat[nw + k] = r[1]
    neuron_names = [f"w{i + 1}" for i in range(nw)] + [r[4] for r in rows]
    return NeuralLoop(c_mat, d_mat, np.concatenate([bv, [r[2] for r in rows]]),
                      list(activations) + [r[3] for r in rows], F, names, neuron_names, name=name,
                      relations=[r.compose(subs) for r in relations])
