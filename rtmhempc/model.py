"""Nonlinear models: a continuous or discrete ``f`` and an output map ``h``.

The model is written once with CasADi operations; from it we build the
discrete map ``F`` (RK4 for continuous models), its Jacobians and ``h``, and
cached, compiled trajectory functions that roll out and linearise a whole
window in one call (the per-step path must not call CasADi once per stage
from Python).
"""
from __future__ import annotations

import inspect
import numbers
import threading

import casadi as ca
import numpy as np

__all__ = ["Model"]


def _positive_int(name, value, minimum=1):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _buffered(fn):
    """``v -> fn(v)`` (one dense vector in, one out) through CasADi's FunctionBuffer.

    The buffer reads and writes NumPy arrays in place, ~4x cheaper than a DM call
    (30 vs 120 us for van der Pol's Ne = Nc = 10 window). One buffer per thread.
    It moves nonzeros only, so ``fn``'s input and output must be dense (checked).
    """
    if not (fn.sparsity_in(0).is_dense() and fn.sparsity_out(0).is_dense()):
        raise ValueError("_buffered needs a function with dense input and output")
    if not hasattr(fn, "buffer"):                       # older CasADi: the plain call
        return lambda v: fn(v).full().ravel()
    bufs = {}

    def evaluate(v):
        b = bufs.get(threading.get_ident())
        if b is None:
            buf, ev = fn.buffer()
            vin, out = np.zeros(fn.size1_in(0)), np.zeros(fn.size1_out(0))
            buf.set_arg(0, memoryview(vin))
            buf.set_res(0, memoryview(out))
            b = bufs[threading.get_ident()] = (buf, ev, vin, out)
        b[2][:] = v
        b[1]()
        return b[3].copy()

    return evaluate


def _takes_u(fn):
    """True when the output map is written ``h(x, u)``: its second positional parameter is
    required (a CasADi Function: two inputs or more)."""
    if isinstance(fn, ca.Function):
        return fn.n_in() >= 2
    try:
        params = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):
        return False
    pos = [q for q in params if q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD)]
    return len(pos) >= 2 and pos[1].default is inspect.Parameter.empty


class _NeedsInput:
    """Stand-in for ``hp``/``hp_x`` of a model with feed-through (they have no ``u``)."""

    def __init__(self, name):
        self.name = name

    def __call__(self, *args):
        raise TypeError(f"{self.name}(x, p) does not exist for a model whose output depends on u "
                        f"(direct feed-through): call {self.name.replace('hp', 'hpu')}(x, u, p)")


class Model:
    """Discrete-time model ``x+ = F(x, u) + w``, ``y = h(x, u) + v``.

    Parameters
    ----------
    f : callable
        ``f(x, u)`` returning ``dx/dt`` (``continuous=True``) or ``x+``
        (``continuous=False``), written with CasADi operations on the
        symbolic column vectors ``x`` (nx) and ``u`` (nu). With ``n_p > 0``
        or ``n_theta > 0``: ``f(x, u, p, theta)`` (an empty vector for a size
        that is 0).
    h : callable
        ``h(x)`` or ``h(x, u)`` returning the output (ny); with ``n_p > 0``
        or ``n_theta > 0`` ``h(x, u, p, theta)``. ``h`` may use ``u`` (direct
        feed-through, ``feedthrough`` is then True): the output sampled at
        ``t_k`` sees the input held at that instant, the one applied at the
        previous sample (zero-order hold: ``y_k = h(x_k, u_{k-1})``,
        ``u_{-1}`` the controller's ``u_prev``), so the loop stays causal.
    nx, nu, ny : int
        Declared dimensions; checked against what ``f`` and ``h`` return.
        ``nu = 0``: a plant without input (``u`` is an empty vector), for an
        estimator (:class:`rtmhempc.Estimator`, ``Problem(Nc=0)``).
    Ts : float
        Sample time in seconds (> 0).
    continuous : bool, optional
        Discretise ``f`` with ``substeps`` RK4 steps per sample.
    substeps : int, optional
        RK4 sub-steps per sample (default 1).
    name : str, optional
        Used for generated code and reports; a C identifier.
    n_p : int, optional
        Number of known parameters ``p`` (measured loads, disturbances,
        scheduled set-up values), given to ``step(..., p=, p_preview=)`` at
        run time. The public maps then take it: ``F(x, u, p)``,
        ``h(x, p)``, ``F_x``, ``F_u``, ``h_x`` alike. With feed-through the
        output maps take ``u`` after ``x``: ``h(x, u[, p])``, ``h_x``, and
        ``h_u`` = dh/du; ``hpu(x, u, p)``, ``hpu_x``, ``hpu_u`` take all three
        for every model.
    n_theta : int, optional
        Number of constant parameters ``theta`` estimated by the MHE part
        (the problem gives their prior and weights: ``Problem(theta_prior=,
        P0_theta=, Q_theta=, theta_bounds=)``). The public maps then take
        it after ``p``: ``F(x, u, p, theta)``, ``h(x, p, theta)``; the
        controllers solve the problem of :meth:`augmented` (docs/tracking.md).

    Examples
    --------
    >>> import rtmhempc as rm
    >>> m = rm.Model(lambda x, u: -x + u, lambda x: x, 1, 1, 1, Ts=0.1)
    >>> float(m.F([1.0], [0.0])[0])  # doctest: +ELLIPSIS
    0.9048...
    """

    def __init__(self, f, h, nx, nu, ny, Ts, continuous=True, substeps=1, name="model", n_p=0,
                 n_theta=0):
        if not callable(f):
            raise TypeError("f must be callable f(x, u)")
        if not callable(h):
            raise TypeError("h must be callable h(x)")
        self.nx = _positive_int("nx", nx)
        self.nu = _positive_int("nu", nu, minimum=0)   # nu = 0: a plant without input (rtmhempc.Estimator)
        self.ny = _positive_int("ny", ny)
        if isinstance(Ts, bool) or not isinstance(Ts, numbers.Real) or not np.isfinite(Ts) or Ts <= 0:
            raise ValueError(f"Ts must be a finite positive number, got {Ts!r}")
        self.Ts = float(Ts)
        if not isinstance(continuous, bool):
            raise TypeError("continuous must be True or False")
        self.continuous = continuous
        self.substeps = _positive_int("substeps", substeps)
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"name must be a C identifier, got {name!r}")
        self.name = name
        self.n_p = _positive_int("n_p", n_p, minimum=0)
        self.n_theta = _positive_int("n_theta", n_theta, minimum=0)

        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        p = ca.SX.sym("p", self.n_p)
        theta = ca.SX.sym("theta", self.n_theta)
        if self.n_p or self.n_theta:
            fx = self._call_user("f", f, x, u, p, theta)
            hx = self._call_user("h", h, x, u, p, theta)
        else:
            fx = self._call_user("f", f, x, u)
            hx = self._call_user("h", h, x, u) if _takes_u(h) else self._call_user("h", h, x)
        if fx.shape != (self.nx, 1):
            raise ValueError(f"f returns shape {fx.shape}, expected ({self.nx}, 1) for nx={self.nx}")
        if hx.shape != (self.ny, 1):
            raise ValueError(f"h returns shape {hx.shape}, expected ({self.ny}, 1) for ny={self.ny}")
        self._derive(x, u, p, fx, hx, theta)

    def _derive(self, x, u, p, fx, hx, theta=None):
        """Everything built from the symbolic ``f`` and ``h`` (also after unpickling)."""
        self.theta_sym = ca.SX(0, 1) if theta is None else theta
        #: the output depends on u (direct feed-through)
        self.feedthrough = bool(ca.depends_on(hx, u))
        if self.n_theta:
            self._derive_theta(x, u, p, fx, hx)
            return
        self.f_expr = fx
        self._f = ca.Function("f", [x, u, p], [fx])
        if self.continuous:
            xn = self._rk4(x, u, p)
        else:
            xn = fx
        self.x_sym, self.u_sym, self.p_sym = x, u, p
        self.F_expr, self.h_expr = xn, hx
        # the public maps take p only when the model has parameters (F(x, u) otherwise)
        xu, xo = ([x, u, p], ["x", "u", "p"]) if self.n_p else ([x, u], ["x", "u"])
        hp, ho = ([x, p], ["x", "p"]) if self.n_p else ([x], ["x"])
        if self.feedthrough:
            hp, ho = [x, u] + hp[1:], ["x", "u"] + ho[1:]
        self.f_x = ca.Function("f_x", xu, [ca.jacobian(fx, x)], xo, ["Ac"])
        self.F = ca.Function("F", xu, [xn], xo, ["xn"])
        self.h = ca.Function("h", hp, [hx], ho, ["y"])
        self.F_x = ca.Function("F_x", xu, [ca.jacobian(xn, x)], xo, ["A"])
        self.F_u = ca.Function("F_u", xu, [ca.jacobian(xn, u)], xo, ["B"])
        self.h_x = ca.Function("h_x", hp, [ca.jacobian(hx, x)], ho, ["C"])
        self.h_u = ca.Function("h_u", hp, [ca.jacobian(hx, u)], ho, ["D"]) if self.feedthrough \
            else None
        # the same with p always (empty when n_p = 0): what the package's own code calls
        self.Fp = ca.Function("Fp", [x, u, p], [xn], ["x", "u", "p"], ["xn"])
        self.hpu = ca.Function("hpu", [x, u, p], [hx], ["x", "u", "p"], ["y"])
        self.hpu_x = ca.Function("hpu_x", [x, u, p], [ca.jacobian(hx, x)], ["x", "u", "p"], ["C"])
        self.hpu_u = ca.Function("hpu_u", [x, u, p], [ca.jacobian(hx, u)], ["x", "u", "p"], ["D"])
        if self.feedthrough:
            self.hp, self.hp_x = _NeedsInput("hp"), _NeedsInput("hp_x")
        else:
            self.hp = ca.Function("hp", [x, p], [hx], ["x", "p"], ["y"])
            self.hp_x = ca.Function("hp_x", [x, p], [ca.jacobian(hx, x)], ["x", "p"], ["C"])
        self.Fp_x = ca.Function("Fp_x", [x, u, p], [ca.jacobian(xn, x)], ["x", "u", "p"], ["A"])
        self.Fp_u = ca.Function("Fp_u", [x, u, p], [ca.jacobian(xn, u)], ["x", "u", "p"], ["B"])
        self._traj_cache = {}

    def _derive_theta(self, x, u, p, fx, hx):
        """The public maps of a model with estimated parameters (``theta`` after ``p``).

        The package's own code never evaluates this model: it solves the problem of
        :meth:`augmented`, whose state carries ``theta``.
        """
        th = self.theta_sym
        self.x_sym, self.u_sym, self.p_sym = x, u, p
        self.f_expr, self.h_expr = fx, hx
        self._fth = ca.Function("f", [x, u, p, th], [fx])
        self._hth = ca.Function("h", [x, u, p, th], [hx])
        xn = self._rk4(x, u, p, th) if self.continuous else fx
        self.F_expr = xn
        xu, xo = [x, u, p, th], ["x", "u", "p", "theta"]
        hp, ho = [x, p, th], ["x", "p", "theta"]
        if self.feedthrough:
            hp, ho = [x, u, p, th], ["x", "u", "p", "theta"]
        self.F = ca.Function("F", xu, [xn], xo, ["xn"])
        self.h = ca.Function("h", hp, [hx], ho, ["y"])
        self.F_x = ca.Function("F_x", xu, [ca.jacobian(xn, x)], xo, ["A"])
        self.F_u = ca.Function("F_u", xu, [ca.jacobian(xn, u)], xo, ["B"])
        self.h_x = ca.Function("h_x", hp, [ca.jacobian(hx, x)], ho, ["C"])
        self._traj_cache = {}

    def augmented(self, n_d=0, d_on="input"):
        """The model whose state also carries ``theta`` and ``n_d`` disturbances.

        ``x_a = [x; theta; d]``: ``theta`` and ``d`` are constant in the model
        (``d theta/dt = 0``, ``d d/dt = 0``; in the estimation window their rows of
        ``w`` make them random walks). ``d_on="input"``: the model sees ``u + d``
        (``n_d = nu``); ``"output"``: ``y = h(x) + d`` (``n_d = ny``).

        Parameters
        ----------
        n_d : int
            Number of disturbance states (0, ``nu`` or ``ny``).
        d_on : {"input", "output"}

        Returns
        -------
        Model
            ``n_theta = 0``, ``nx + n_theta + n_d`` states, the same ``n_p``.
        """
        nx, J = self.nx, self.n_theta
        if self.n_theta:
            fth, hth = self._fth, self._hth
        else:
            fth = ca.Function("f", [self.x_sym, self.u_sym, self.p_sym, self.theta_sym],
                              [self._f(self.x_sym, self.u_sym, self.p_sym)])
            hth = ca.Function("h", [self.x_sym, self.u_sym, self.p_sym, self.theta_sym],
                              [self.h_expr])

        def split(xa):
            return xa[:nx], xa[nx:nx + J], xa[nx + J:]

        def f_a(xa, u, p=None, _theta=None):
            x, th, d = split(xa)
            p = ca.SX(0, 1) if p is None else p
            ue = u + d if (n_d and d_on == "input") else u
            dx = fth(x, ue, p, th)
            keep = th if not self.continuous else ca.SX.zeros(J)
            dk = d if not self.continuous else ca.SX.zeros(n_d)
            return ca.vertcat(dx, keep, dk)

        def h_a(xa, u=None, p=None, _theta=None):
            x, th, d = split(xa)
            p = ca.SX(0, 1) if p is None else p
            u = ca.SX.zeros(self.nu) if u is None else u
            ue = u + d if (n_d and d_on == "input") else u     # feed-through sees u + d too
            y = hth(x, ue, p, th)
            return y + d if (n_d and d_on == "output") else y

        if self.n_p:
            f_user, h_user = f_a, h_a
        elif self.feedthrough:
            f_user, h_user = (lambda xa, u: f_a(xa, u)), (lambda xa, u: h_a(xa, u))
        else:
            f_user, h_user = (lambda xa, u: f_a(xa, u)), (lambda xa: h_a(xa))
        return Model(f_user, h_user, nx + J + n_d, self.nu, self.ny, self.Ts,
                     continuous=self.continuous, substeps=self.substeps, name=self.name,
                     n_p=self.n_p)

    def p_zero(self):
        """The parameter vector used where none is given: zeros (n_p,)."""
        return np.zeros(self.n_p)

    def output(self, x, u=None, p=None, theta=None):
        """``h(x, u, p)`` (``h(x, u, p, theta)`` with estimated parameters) as a vector (ny,);
        ``u`` (the input held when y is sampled), ``p`` and ``theta`` default to zeros (``u``
        matters only with feed-through)."""
        u = np.zeros(self.nu) if u is None else u
        p = self.p_zero() if p is None else p
        args = [np.asarray(a, float) for a in (x, u, p)]
        if self.n_theta:
            th = np.zeros(self.n_theta) if theta is None else np.asarray(theta, float)
            return np.asarray(self._hth(*args, th), float).reshape(-1)
        if theta is not None:
            raise ValueError("theta: the model has no estimated parameters (n_theta = 0)")
        return np.asarray(self.hpu(*args), float).reshape(-1)

    # -- pickling: CasADi Functions pickle, bare SX expressions and the compiled caches do not
    _PLAIN = ("nx", "nu", "ny", "Ts", "continuous", "substeps", "name", "n_p", "n_theta")

    def __getstate__(self):
        args = [self.x_sym, self.u_sym, self.p_sym] + ([self.theta_sym] if self.n_theta else [])
        fh = ca.Function("fh", args, [self.f_expr, self.h_expr])
        return {"fh": fh, **{k: getattr(self, k) for k in self._PLAIN}}

    def __setstate__(self, state):
        for k in self._PLAIN:
            setattr(self, k, state.get(k, 0))
        x, u, p = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu), ca.SX.sym("p", self.n_p)
        th = ca.SX.sym("theta", self.n_theta)
        fx, hx = state["fh"](x, u, p, *([th] if self.n_theta else []))
        self._derive(x, u, p, fx, hx, th)

    def _call_user(self, name, fn, *args):
        try:
            out = fn(*args)
        except Exception as exc:  # the user's function failed on symbols
            raise ValueError(f"{name} could not be evaluated on CasADi symbols: {exc}") from exc
        if isinstance(out, (list, tuple)):
            out = ca.vertcat(*out)
        try:
            out = ca.SX(out)
        except Exception as exc:
            raise TypeError(f"{name} must return a CasADi expression or a list of them") from exc
        if out.shape[0] == 1 and out.shape[1] > 1:
            out = out.T
        return out

    def _rk4(self, x, u, p, *theta):
        h = self.Ts / self.substeps
        f = self._fth if theta else self._f
        xk = x
        for _ in range(self.substeps):
            k1 = f(xk, u, p, *theta)
            k2 = f(xk + h / 2 * k1, u, p, *theta)
            k3 = f(xk + h / 2 * k2, u, p, *theta)
            k4 = f(xk + h * k3, u, p, *theta)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return xk

    # -- window functions used by the LTV path ---------------------------------
    def _window_symbols(self, N):
        """Symbols ``x0, U, W, lo, hi, P`` of an ``N``-stage window function."""
        return (ca.SX.sym("x0", self.nx), ca.SX.sym("U", self.nu, N), ca.SX.sym("W", self.nx, N),
                ca.SX.sym("lo", self.nx), ca.SX.sym("hi", self.nx), ca.SX.sym("P", self.n_p, N))

    def window(self, N, n_out, sens=None):
        """``trajectory(N)`` plus ``h`` and ``dh/dx`` at the first ``n_out`` nodes, in one call.

        ``(x0, U, W, lo, hi[, P, Po, Uo]) -> (X, Fv, A, B, Yh, C[, M])`` (``P``: the stage
        parameters, n_p x N, ``Po`` those of the output nodes, n_p x n_out, ``Uo`` the
        inputs held at the output nodes, nu x n_out, for a model with feed-through; zero
        when omitted): one compiled call per
        step instead of one per stage (or per function) from Python. With
        ``sens = (ne, iw0, iu0, nz[, G, blocks])`` also the condensing sensitivities
        ``M`` ((N+1) x nx x nz): ``M_0 = [I 0]``, ``M_{n+1} = A_n M_n + E_n`` with
        ``E_n`` the noise channels ``G`` (the identity by default) at column
        ``iw0 + n nw`` (``n < ne``) or ``B_n`` at ``iu0 + b nu`` (the inputs, ``b``
        the block of control stage ``n - ne``, itself by default) — the recursion of
        ``Condenser.build``, evaluated in CasADi instead of N NumPy products.
        """
        key = ("win", N, n_out, sens)
        if key not in self._traj_cache:
            x0, U, W, lo, hi, P = self._window_symbols(N)
            Po = ca.SX.sym("Po", self.n_p, n_out)
            Uo = ca.SX.sym("Uo", self.nu, n_out)
            X, Fv, A, B = self.trajectory(N)(x0, U, W, lo, hi, P)
            Yh, C = self.outputs(n_out)(X[:, :n_out], Uo, Po) if n_out else \
                (ca.SX(self.ny, 0), ca.SX(self.ny, 0))
            outs = [X, Fv, A, B, Yh, C]
            if sens is not None:
                outs.append(self._sensitivities(A, B, N, *sens))
            # one flat input and output: each DM conversion costs as much as the evaluation
            flat = ca.Function(f"win{N}_{n_out}", [ca.vertcat(x0, ca.vec(U), ca.vec(W), lo, hi,
                                                              ca.vec(P), ca.vec(Po), ca.vec(Uo))],
                               [ca.densify(ca.vertcat(*[ca.vec(o) for o in outs]))])
            sizes = np.cumsum([0] + [o.numel() for o in outs])
            shapes = [o.shape for o in outs]
            evaluate = _buffered(flat)
            nx, nu, n_p = self.nx, self.nu, self.n_p

            def call(x0v, Uv, Wv, lov, hiv, Pv=None, Pov=None, Uov=None):
                Pv = np.zeros(n_p * N) if Pv is None else np.asarray(Pv, float).ravel(order="F")
                Pov = np.zeros(n_p * n_out) if Pov is None else np.asarray(Pov, float).ravel(order="F")
                Uov = np.zeros(nu * n_out) if Uov is None else np.asarray(Uov, float).ravel(order="F")
                v = np.concatenate([x0v, Uv.ravel(order="F"), Wv.ravel(order="F"), lov, hiv, Pv, Pov,
                                    Uov])
                r = evaluate(v)
                res = [r[a:b].reshape(sh, order="F") for a, b, sh in zip(sizes[:-1], sizes[1:], shapes)]
                if sens is not None:
                    res[-1] = res[-1].reshape(N + 1, nx, -1)
                return res

            self._traj_cache[key] = call
        return self._traj_cache[key]

    def _sensitivities(self, A, B, N, ne, iw0, iu0, nz, G=None, blocks=None):
        """SX ((N+1) nx x nz): the stacked M_n of ``window(..., sens)``.

        ``G`` (rows of the noise channels, None: the identity) and ``blocks`` (the
        input block of each control stage, None: one per stage) are the optional
        fifth and sixth entries of ``sens``.
        """
        nx, nu = self.nx, self.nu
        E = ca.SX.eye(nx) if G is None else ca.SX(ca.DM(np.array(G, float)))
        nw = E.shape[1]
        Mn = ca.horzcat(ca.SX.eye(nx), ca.SX(nx, nz - nx))
        Ms = [Mn]
        for n in range(N):
            Mn = A[:, n * nx:(n + 1) * nx] @ Mn
            if n < ne:
                c = iw0 + n * nw
                Mn[:, c:c + nw] = Mn[:, c:c + nw] + E
            else:
                c = iu0 + (n - ne if blocks is None else blocks[n - ne]) * nu
                Mn[:, c:c + nu] = Mn[:, c:c + nu] + B[:, n * nu:(n + 1) * nu]
            Ms.append(Mn)
        return ca.vertcat(*Ms)

    def trajectory(self, N):
        """Compiled window function for ``N`` stages (cached).

        ``(x0, U, W, lo, hi, P) -> (X, Fv, A, B)`` with ``U`` (nu x N), ``W``
        (nx x N), ``P`` (n_p x N, the stage parameters): the rollout ``x_{j+1} = clip(F(x_j, u_j) + w_j, lo, hi)``
        at ``X`` (nx x N+1), ``Fv_j = F(x_j, u_j)`` and the Jacobians
        ``A_j = dF/dx``, ``B_j = dF/du`` at each node, horizontally stacked.
        The clip keeps the nominal of an unstable model finite (a node that
        leaves the state box is held on it); inside the box it is a no-op.
        """
        key = ("traj", N)
        if key not in self._traj_cache:
            x0, U, W, lo, hi, P = self._window_symbols(N)
            fab = ca.Function("fab", [self.x_sym, self.u_sym, self.p_sym],
                              [self.F_expr, ca.jacobian(self.F_expr, self.x_sym),
                               ca.jacobian(self.F_expr, self.u_sym)])
            xs, Fs, As, Bs = [x0], [], [], []
            for j in range(N):
                xn, Aj, Bj = fab(xs[-1], U[:, j], P[:, j])
                xs.append(ca.fmin(ca.fmax(xn + W[:, j], lo), hi))
                Fs.append(xn)
                As.append(Aj)
                Bs.append(Bj)
            X = ca.horzcat(*xs)
            empty = lambda n: ca.SX(self.nx, 0)  # noqa: E731
            Fv = ca.horzcat(*Fs) if N else empty(0)
            A = ca.horzcat(*As) if N else empty(0)
            B = ca.horzcat(*Bs) if N else empty(0)
            self._traj_cache[key] = ca.Function(f"traj{N}", [x0, U, W, lo, hi, P], [X, Fv, A, B])
        return self._traj_cache[key]

    def outputs(self, N):
        """Compiled ``X (nx x N), U (nu x N), P (n_p x N) -> (Y (ny x N), C (ny x nx*N))``
        (cached); ``U`` are the inputs held at the nodes (used with feed-through only)."""
        key = ("out", N)
        if key not in self._traj_cache:
            hc = ca.Function("hc", [self.x_sym, self.u_sym, self.p_sym],
                             [self.h_expr, ca.jacobian(self.h_expr, self.x_sym)])
            self._traj_cache[key] = hc.map(N)
        return self._traj_cache[key]

    def simulate(self, x0, U, W=None, box=None, P=None):
        """Roll out the discrete model from ``x0`` over the inputs ``U`` (N x nu).

        ``box = (lo, hi)`` holds every node inside it (see :meth:`trajectory`);
        ``P`` (N x n_p) are the stage parameters (default zero).
        """
        U = np.atleast_2d(np.asarray(U, float))
        N = U.shape[0]
        W = np.zeros((N, self.nx)) if W is None else np.atleast_2d(np.asarray(W, float))
        big = np.full(self.nx, np.inf)
        lo, hi = (-big, big) if box is None else box
        P = np.zeros((N, self.n_p)) if P is None else np.asarray(P, float).reshape(N, self.n_p)
        X = self.trajectory(N)(np.clip(np.asarray(x0, float), lo, hi), U.T, W.T, lo, hi, P.T)[0]
        return np.asarray(X).T

    def __repr__(self):
        kind = "continuous, RK4" if self.continuous else "discrete"
        extra = (f", n_p={self.n_p}" if self.n_p else "") + \
            (f", n_theta={self.n_theta}" if self.n_theta else "")
        return (f"Model({self.name!r}, nx={self.nx}, nu={self.nu}, ny={self.ny}, Ts={self.Ts}, "
                f"{kind}{extra})")
