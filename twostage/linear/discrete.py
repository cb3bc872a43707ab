"""Discrete-time fixed-endpoint LQ of Chapter 5: (5.2)-(5.5) with the lookup scheme (5.28).

Problem (P5) with ``x_{k+1} = A^D x_k + B^D u_k`` (5.1), ``(A^D, B^D)`` the ZOH
discretisation (5.2) and ``Q^D = Ts Q``, ``R^D = Ts R``:

* outer stage: reach ``x_{Ns} = r_{Ns}`` from ``x_0`` minimising
  ``1/2 sum_{k=0}^{Ns-1} (|u_k|^2_{R^D} + |x_k|^2_{Q^D})``;
* inner stage: reach ``x_N = r_N`` from ``r_{Ns}`` minimising
  ``1/2 sum_{k=Ns}^{N-1} |u_k|^2_{R^D}``.

Their minimum values are ``|x0|^2_Xi1 + 2 x0^T Xi2 r_Ns + |r_Ns|^2_Xi3`` (5.3a)-(5.3c)
and ``1/2 |(A^D)^{N-Ns} r_Ns - r_N|^2_{Delta^D(Ns, N)^-1}`` (5.3d), (EP5).

Recursions (5.4), run once backwards from ``S_{N_o} = 0``, ``V_{N_o} = I``, ``P_{N_o} = 0``::

    K_k   = (B^T S_{k+1} B + R)^-1 B^T S_{k+1} A                 (5.4a)
    S_k   = A^T S_{k+1} (A - B K_k) + Q                          (5.4b)
    V_k   = (A - B K_k)^T V_{k+1}                                (5.4c)
    P_k   = P_{k+1} - V_{k+1}^T B (B^T S_{k+1} B + R)^-1 B^T V_{k+1}   (5.4d)
    K^u_k = (B^T S_{k+1} B + R)^-1 B^T                           (5.4e)
    H_k   = K_k - K^u_k V_{k+1} P_k^-1 V_k^T                     (5.4f)
    L_k   = K^u_k V_{k+1} P_k^-1                                 (5.4g)

Derivation (discrete analogue of :mod:`twostage.linear.riccati`): with ``nu`` the
multiplier of ``x_{N_o} = r``, dynamic programming on
``J_k(x, nu) = 1/2 x^T S_k x + nu^T (V_k^T x - r) + 1/2 nu^T P_k nu`` reproduces
(5.4a)-(5.4e) exactly, the minimising control being
``u_k = -K_k x - K^u_k V_{k+1} nu`` and ``nu = P_k^-1 (r - V_k^T x_k)``, which is
(5.4f)-(5.4g).  Hence the cost-to-go with ``k`` steps elapsed is
``1/2 x^T S_k x - 1/2 (V_k^T x - r)^T P_k^-1 (V_k^T x - r)`` and, with
``W_k = (-P_k)^-1``::

    Xi1 = 1/2 (S_k + V_k W_k V_k^T),   Xi2 = -1/2 V_k W_k,   Xi3 = 1/2 W_k.

Lookup (Section 5.4, (5.28), Remark 5.1)
----------------------------------------
The recursions are time invariant and run backwards, so every quantity depends on
the number of steps to go only: the gains of a switching time ``Ns`` are
``H_{k[Ns]} = H_{N_o-(Ns-k)}``, ``L_{k[Ns]} = L_{N_o-(Ns-k)}`` (5.28) and
``H_{k[Ns-1]} = H_{k+1[Ns]}`` (Remark 5.1).  The same holds for ``S, V, P`` and
therefore for ``Xi1..Xi3``: :class:`DiscreteLQ` runs (5.4) once for a long horizon
``N_o`` and every horizon ``Ns <= N_o`` is a lookup at index ``N_o - Ns``.

Conditioning
------------
``P_{N_o} = 0`` and ``P_k`` has the rank of the ``(N_o - k)``-step reachability
matrix ``[B, AB, ..., A^{N_o-k-1} B]``: it is singular for the last few steps
(``N_o - k < `` the controllability index, e.g. the last step for the double
integrator).  ``P_k^-1`` in (5.4f)-(5.4g) is then replaced by the pseudo-inverse
restricted to that (structural) rank, computed from an eigendecomposition of the
symmetric ``-P_k``.  Along optimal arcs ``r - V_k^T x_k`` lies in the range of
``P_k`` and ``B^T V_{k+1}`` vanishes on its null space, so the resulting controls
are the exact optimal ones (the null-space part of ``nu`` does not affect
``u_k``).  The cost matrices ``Xi`` need ``P`` invertible: :meth:`outer_cost`
requires ``Ns >= min_horizon``.

Thesis typos found (checked against a direct transcription of (P5))
-------------------------------------------------------------------
* (5.3a)-(5.3c) sum over ``k = 0..N-1``; the outer-stage cost of (P5) only runs to
  ``Ns - 1`` (the inner stage is accounted for by the (5.3d) term), so the sums
  must stop at ``Ns - 1``.  (With ``N_o = Ns`` as stated after (5.4) the gains
  beyond ``Ns - 1`` do not even exist.)
* (5.4h) writes ``Lbar_k = sum_{j<k} Phibar(k, j) B L_j``; the input applied at
  step ``j`` first enters ``x_{j+1}``, so the closed-loop solution
  ``x_k = Phibar(k, 0) x_0 - Lbar_k r`` needs ``Phibar(k, j+1) B^D L_j``
  (also ``B`` must be ``B^D``).  Equivalently ``Lbar_{k+1} = (A - B H_k) Lbar_k + B L_k``.
  The product in ``Phibar(k, j)`` is ordered ``(A-BH_{k-1}) ... (A-BH_j)``.
* The 1/2 factors are consistent: (P5) reads ``1/2 sum (|u|^2_R + |x|^2_Q)`` (the 1/2
  multiplies both terms, as in the continuous (4.31)), and (5.3a)-(5.3c) carry the
  same 1/2, with ``Hbar_k = H_k Phibar(k, 0)`` (sign opposite to (4.32a), matched by
  the minus sign of the second term of (5.3b)).  The inner-stage term 1/2 of
  (EP5) equals ``1/2 sum |u^i_k|^2_{R^D}`` under (5.5b).  The prose before (P5)
  drops the 1/2 (irrelevant for the minimiser).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from twostage import values as v
from twostage.errors import ConfigError, SolverError
from twostage.linear.outer_cost import OuterCost
from twostage.linear.lti import discretize_zoh

__all__ = ["DiscreteLQ"]


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _spd_inv(M: np.ndarray, what: str) -> np.ndarray:
    try:
        c = sla.cho_factor(_sym(M), lower=True)
    except np.linalg.LinAlgError:
        raise SolverError(f"{what} is not positive definite") from None
    return _sym(sla.cho_solve(c, np.eye(M.shape[0])))


def _psd_pinv(M: np.ndarray, rank: int) -> np.ndarray:
    """Pseudo-inverse of symmetric PSD ``M`` restricted to its top ``rank`` eigenpairs."""
    n = M.shape[0]
    if rank == 0:
        return np.zeros((n, n))
    w, U = np.linalg.eigh(_sym(M))
    w, U = w[n - rank:], U[:, n - rank:]
    keep = w > 100 * n * np.finfo(float).eps * max(w[-1], 0.0)
    w, U = w[keep], U[:, keep]
    return _sym((U / w) @ U.T)


class DiscreteLQ:
    """Precomputed discrete fixed-endpoint LQ machinery (5.3)-(5.5) for horizons up to ``N_o``.

    Parameters
    ----------
    Ad, Bd : (n, n), (n, m), the discrete system (5.1)/(5.2).
    QD, RD : (n, n) PSD and (m, m) PD weights, ``Q^D = Ts Q``, ``R^D = Ts R`` (see :meth:`from_continuous`).
    N_o : int >= 1, the long boundary time of (5.4) (Section 5.4).
    rank_rtol : relative singular-value threshold used to get the structural rank of ``P_k``
        from the reachability matrix (see module docstring).

    Attributes (thesis indexing ``k = 0..N_o``; "steps to go" is ``N_o - k``)
    ----------
    S, V, P : (N_o+1, n, n) arrays of (5.4b)-(5.4d), ``S[N_o] = 0``, ``V[N_o] = I``, ``P[N_o] = 0``.
    K, Ku : (N_o, m, n) arrays of (5.4a), (5.4e).
    H, L : (N_o, m, n) arrays of (5.4f)-(5.4g) (pseudo-inverse where ``P_k`` is singular).
    P_rank : (N_o+1,) int array, rank of ``P_k``.
    min_horizon : smallest ``Ns`` for which ``P_{N_o-Ns}`` is invertible (controllability index).
    Ts : sampling time when built by :meth:`from_continuous`, else ``None``.
    """

    def __init__(self, Ad, Bd, QD, RD, N_o: int, *, rank_rtol: float = 1e-9) -> None:
        Ad = v.matrix(Ad, "Ad")
        if Ad.shape[0] != Ad.shape[1]:
            raise ConfigError(f"Ad: must be square, got shape {Ad.shape}")
        n = Ad.shape[0]
        Bd = v.matrix(Bd, "Bd")
        if Bd.shape[0] != n:
            raise ConfigError(f"Bd: expected {n} rows to match Ad, got {Bd.shape[0]}")
        m = Bd.shape[1]
        QD = v.positive_semidefinite(v.matrix(QD, "QD", (n, n)), "QD")
        RD = v.positive_definite(v.matrix(RD, "RD", (m, m)), "RD")
        if isinstance(N_o, bool) or not isinstance(N_o, (int, np.integer)) or N_o < 1:
            raise ConfigError(f"N_o: must be a positive integer, got {N_o!r}")
        N_o = int(N_o)
        self.Ad, self.Bd, self.QD, self.RD, self.N_o = Ad, Bd, QD, RD, N_o
        self.n, self.m = n, m
        self.Ts: float | None = None          # sampling time, set by from_continuous
        self._RDinv = _spd_inv(RD, "RD")
        self._G = _sym(Bd @ self._RDinv @ Bd.T)

        # structural rank of P_k: rank of the j-step reachability matrix, j = N_o - k steps to go
        ranks = [0]
        blocks, Mk = [], Bd
        for _ in range(min(n, N_o)):
            blocks.append(Mk)
            Mk = Ad @ Mk
            s = np.linalg.svd(np.hstack(blocks), compute_uv=False)
            ranks.append(int(np.sum(s > rank_rtol * s[0])) if s[0] > 0 else 0)
        ranks += [ranks[-1]] * (N_o + 1 - len(ranks))
        steps_rank = np.array(ranks)                                   # indexed by steps to go
        self.P_rank = steps_rank[::-1].copy()                           # indexed by k
        full = np.nonzero(steps_rank == n)[0]
        self.min_horizon: int | None = int(full[0]) if full.size else None

        S = np.zeros((N_o + 1, n, n))
        V = np.zeros((N_o + 1, n, n))
        P = np.zeros((N_o + 1, n, n))
        W = np.zeros((N_o + 1, n, n))                                   # (-P_k)^+ (= -P_k^-1 when invertible)
        K = np.zeros((N_o, m, n))
        Ku = np.zeros((N_o, m, n))
        H = np.zeros((N_o, m, n))
        L = np.zeros((N_o, m, n))
        V[N_o] = np.eye(n)
        A, B = Ad, Bd
        for k in range(N_o - 1, -1, -1):
            Sn = S[k + 1]
            Minv = _spd_inv(B.T @ Sn @ B + RD, "B^T S B + R")
            Ku[k] = Minv @ B.T                                          # (5.4e)
            K[k] = Ku[k] @ Sn @ A                                       # (5.4a)
            Acl = A - B @ K[k]
            S[k] = _sym(A.T @ Sn @ Acl + QD)                            # (5.4b)
            V[k] = Acl.T @ V[k + 1]                                     # (5.4c)
            BtV = B.T @ V[k + 1]
            P[k] = _sym(P[k + 1] - BtV.T @ Minv @ BtV)                  # (5.4d)
            W[k] = _psd_pinv(-P[k], int(self.P_rank[k]))
            H[k] = K[k] + Ku[k] @ V[k + 1] @ W[k] @ V[k].T              # (5.4f)
            L[k] = -Ku[k] @ V[k + 1] @ W[k]                             # (5.4g)
        self.S, self.V, self.P, self.K, self.Ku, self.H, self.L = S, V, P, K, Ku, H, L
        self._W = W
        # Delta^D (5.3d) by steps j = N - Ns: Delta(0) = 0, Delta(j+1) = A Delta(j) A^T + B R^-1 B^T
        self._delta = [np.zeros((n, n))]
        self._Apow = [np.eye(n)]
        self._delta_chol: dict[int, tuple] = {}      # n_steps -> cho_factor(Delta^D) (the same bits each call)
        self._inner_gains: dict[int, list] = {}      # n_steps -> [-(R^D)^-1 B^T (A^T)^{N-k-1}] for k = Ns..N-1

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_continuous(cls, A, B, Q, R, Ts: float, N_o: int, **kwargs) -> "DiscreteLQ":
        """ZOH discretisation (5.2) with ``Q^D = Ts Q``, ``R^D = Ts R``.

        Parameters
        ----------
        A, B : (n, n), (n, m) continuous-time system matrices.
        Q, R : (n, n) PSD and (m, m) PD continuous-time weights.
        Ts : float > 0, the sampling period.
        N_o : int, the boundary time of the recursions (steps).
        **kwargs : passed to :class:`DiscreteLQ` (``rank_rtol``).

        Returns
        -------
        DiscreteLQ with the attribute ``Ts``.
        """
        Ts = v.positive_scalar(Ts, "Ts")
        Ad, Bd = discretize_zoh(v.matrix(A, "A"), v.matrix(B, "B"), Ts)
        obj = cls(Ad, Bd, Ts * v.matrix(Q, "Q"), Ts * v.matrix(R, "R"), N_o, **kwargs)
        obj.Ts = Ts
        return obj

    # ------------------------------------------------------------------ helpers
    def _check_Ns(self, Ns, *, need_invertible: bool) -> int:
        if isinstance(Ns, bool) or not isinstance(Ns, (int, np.integer)):
            raise ConfigError(f"Ns: must be an integer, got {Ns!r}")
        Ns = int(Ns)
        if not 1 <= Ns <= self.N_o:
            raise ConfigError(f"Ns: must be in [1, N_o = {self.N_o}], got {Ns}")
        if need_invertible and (self.min_horizon is None or Ns < self.min_horizon):
            raise ConfigError(
                f"Ns: {Ns} steps are too few to reach an arbitrary switching state "
                f"(P_(N_o-Ns) singular; min_horizon = {self.min_horizon})"
            )
        return Ns

    def _power(self, j: int) -> np.ndarray:
        while len(self._Apow) <= j:
            self._Apow.append(self.Ad @ self._Apow[-1])
        return self._Apow[j]

    # ------------------------------------------------------------------ outer stage
    def outer_cost(self, Ns: int) -> OuterCost:
        """``Xi1^D, Xi2^D, Xi3^D`` for switching time ``Ns`` by lookup at ``k = N_o - Ns`` (cost-to-go).

        ``Xi1 = 1/2 (S_k - V_k P_k^-1 V_k^T)``, ``Xi2 = 1/2 V_k P_k^-1``, ``Xi3 = -1/2 P_k^-1``; equal to the
        sums (5.3a)-(5.3c) (see :meth:`outer_cost_sums`).  ``horizon`` is ``Ns`` (steps).

        Parameters
        ----------
        Ns : int in ``[1, N_o]``, the switching time (steps). At least ``min_horizon``.

        Returns
        -------
        OuterCost
        """
        Ns = self._check_Ns(Ns, need_invertible=True)
        k = self.N_o - Ns
        S, V, W = self.S[k], self.V[k], self._W[k]
        return OuterCost(_sym(0.5 * (S + V @ W @ V.T)), -0.5 * V @ W, _sym(0.5 * W), float(Ns))

    def gains(self, Ns: int) -> tuple[np.ndarray, np.ndarray]:
        """``(H_{k[Ns]}, L_{k[Ns]})`` for ``k = 0..Ns-1``, each (Ns, m, n), by the lookup (5.28).

        Parameters
        ----------
        Ns : int in ``[1, N_o]``, the switching time (steps).

        Returns
        -------
        (H, L) : two (Ns, m, n) arrays (views).
        """
        Ns = self._check_Ns(Ns, need_invertible=False)
        k0 = self.N_o - Ns
        return self.H[k0:], self.L[k0:]

    def closed_loop(self, Ns: int) -> tuple[np.ndarray, np.ndarray]:
        """``Phibar(k, 0)`` and ``Lbar_k`` for ``k = 0..Ns`` (each (Ns+1, n, n)), (5.4h) corrected.

        The closed loop of (5.5a) is ``x_k = Phibar(k, 0) x_0 - Lbar_k r_Ns`` with
        ``Phibar(k+1, 0) = (A - B H_k) Phibar(k, 0)`` and ``Lbar_{k+1} = (A - B H_k) Lbar_k + B L_k``.

        Parameters
        ----------
        Ns : int in ``[1, N_o]``, the switching time (steps).

        Returns
        -------
        (Phibar, Lbar) : two (Ns+1, n, n) arrays.
        """
        H, L = self.gains(Ns)
        n = self.n
        Phi = np.empty((Ns + 1, n, n))
        Lb = np.empty((Ns + 1, n, n))
        Phi[0], Lb[0] = np.eye(n), np.zeros((n, n))
        for k in range(Ns):
            Acl = self.Ad - self.Bd @ H[k]
            Phi[k + 1] = Acl @ Phi[k]
            Lb[k + 1] = Acl @ Lb[k] + self.Bd @ L[k]
        return Phi, Lb

    def transition(self, Ns: int, k: int, j: int) -> np.ndarray:
        """``Phibar_[Ns](k, j) = (A - B H_{k-1[Ns]}) ... (A - B H_{j[Ns]})`` for ``0 <= j <= k <= Ns`` (5.4h).

        Parameters
        ----------
        Ns : int in ``[1, N_o]``, the switching time (steps).
        k, j : ints with ``0 <= j <= k <= Ns``.

        Returns
        -------
        (n, n) array
        """
        H, _ = self.gains(Ns)
        if not 0 <= j <= k <= Ns:
            raise ConfigError(f"(k, j): need 0 <= j <= k <= Ns = {Ns}, got ({k}, {j})")
        M = np.eye(self.n)
        for i in range(j, k):
            M = (self.Ad - self.Bd @ H[i]) @ M
        return M

    def outer_cost_sums(self, Ns: int) -> OuterCost:
        """``Xi1^D..Xi3^D`` by the sums (5.3a)-(5.3c) over the closed loop, ``k = 0..Ns-1`` (typo-corrected).

        Parameters
        ----------
        Ns : int in ``[1, N_o]``, the switching time (steps). At least ``min_horizon``.

        Returns
        -------
        OuterCost
        """
        Ns = self._check_Ns(Ns, need_invertible=True)
        H, L = self.gains(Ns)
        Phi, Lb = self.closed_loop(Ns)
        Q, R = self.QD, self.RD
        n = self.n
        X1, X2, X3 = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        for k in range(Ns):
            Hb = H[k] @ Phi[k]                                          # Hbar_k
            E = H[k] @ Lb[k] - L[k]                                     # u_k = -Hbar_k x0 + E r
            X1 += Phi[k].T @ Q @ Phi[k] + Hb.T @ R @ Hb                 # (5.3a)
            X2 += -Phi[k].T @ Q @ Lb[k] - Hb.T @ R @ E                  # (5.3b)
            X3 += Lb[k].T @ Q @ Lb[k] + E.T @ R @ E                     # (5.3c)
        return OuterCost(_sym(0.5 * X1), 0.5 * X2, _sym(0.5 * X3), float(Ns))

    def outer_control(self, k: int, x_k, Ns: int, r_Ns) -> np.ndarray:
        """One step of (5.5a): ``u_k = -H_{k[Ns]} x_k - L_{k[Ns]} r_Ns`` for ``0 <= k < Ns``; shape (m,).

        Parameters
        ----------
        k : int in ``[0, Ns)``; x_k : (n,) the current state.
        Ns : int in ``[1, N_o]``, the switching time (steps).
        r_Ns : (n,) the switching state.

        Returns
        -------
        (m,) array
        """
        H, L = self.gains(Ns)
        if not 0 <= k < Ns:
            raise ConfigError(f"k: must be in [0, Ns = {Ns}), got {k}")
        x_k = v.vector(x_k, "x_k", self.n)
        r_Ns = v.vector(r_Ns, "r_Ns", self.n)
        return -H[k] @ x_k - L[k] @ r_Ns

    def outer_controls(self, x0, Ns: int, r_Ns) -> tuple[np.ndarray, np.ndarray]:
        """Apply (5.5a) from ``x0`` for ``Ns`` steps; returns ``(u (Ns, m), x (Ns+1, n))`` with ``x[Ns] = r_Ns``.

        Parameters
        ----------
        x0 : (n,) initial state.
        Ns : int in ``[1, N_o]``, the switching time (steps).
        r_Ns : (n,) the switching state.

        Returns
        -------
        (u, x) : (Ns, m) controls and (Ns+1, n) states.
        """
        H, L = self.gains(Ns)
        x0 = v.vector(x0, "x0", self.n)
        r_Ns = v.vector(r_Ns, "r_Ns", self.n)
        u = np.empty((Ns, self.m))
        x = np.empty((Ns + 1, self.n))
        x[0] = x0
        for k in range(Ns):
            u[k] = -H[k] @ x[k] - L[k] @ r_Ns
            x[k + 1] = self.Ad @ x[k] + self.Bd @ u[k]
        return u, x

    # ------------------------------------------------------------------ inner stage
    def delta(self, n_steps: int) -> np.ndarray:
        """``Delta^D(Ns, N)`` of (5.3d) with ``n_steps = N - Ns`` (it depends on the difference only).

        Parameters
        ----------
        n_steps : int >= 0, ``N - Ns``.

        Returns
        -------
        (n, n) symmetric array
        """
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ConfigError(f"n_steps: must be a non-negative integer, got {n_steps!r}")
        while len(self._delta) <= n_steps:
            self._delta.append(_sym(self.Ad @ self._delta[-1] @ self.Ad.T + self._G))
        return self._delta[int(n_steps)]

    def _inner_nu(self, n_steps: int, r_Ns, r_N) -> tuple[np.ndarray, np.ndarray]:
        r_Ns = v.vector(r_Ns, "r_Ns", self.n)
        r_N = v.vector(r_N, "r_N", self.n)
        D = self.delta(n_steps)
        e = self._power(n_steps) @ r_Ns - r_N
        c = self._delta_chol.get(n_steps)
        if c is None:
            try:
                c = sla.cho_factor(D, lower=True)
            except np.linalg.LinAlgError:
                raise ConfigError(f"n_steps: Delta^D is singular for {n_steps} inner steps (too short)") from None
            self._delta_chol[n_steps] = c
        return e, sla.cho_solve(c, e)

    def inner_cost(self, n_steps: int, r_Ns, r_N) -> float:
        """``1/2 |(A^D)^{N-Ns} r_Ns - r_N|^2_{Delta^D(Ns,N)^-1}`` (EP5), ``n_steps = N - Ns``.

        Parameters
        ----------
        n_steps : int > 0, ``N - Ns``.
        r_Ns, r_N : (n,) switching and terminal states.

        Returns
        -------
        float
        """
        e, nu = self._inner_nu(n_steps, r_Ns, r_N)
        return 0.5 * float(e @ nu)

    def inner_controls(self, n_steps: int, r_Ns, r_N) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop inner controls (5.5b) for ``k = Ns..N-1`` and the resulting states.

        ``u_k = -(R^D)^-1 B^T (A^T)^{N-k-1} Delta^D(Ns,N)^-1 ((A^D)^{N-Ns} r_Ns - r_N)``.
        Returns ``(u (n_steps, m), x (n_steps+1, n))`` with ``x[0] = r_Ns`` and ``x[-1] = r_N``.

        Parameters
        ----------
        n_steps : int > 0, ``N - Ns``.
        r_Ns, r_N : (n,) switching and terminal states.
        """
        _, nu = self._inner_nu(n_steps, r_Ns, r_N)
        gains = self._inner_gains.get(n_steps)
        if gains is None:
            RiBt = self._RDinv @ self.Bd.T
            gains = self._inner_gains[n_steps] = [-RiBt @ self._power(n_steps - 1 - i).T for i in range(n_steps)]
        u = np.array([G @ nu for G in gains]).reshape(n_steps, self.m)
        x = np.empty((n_steps + 1, self.n))
        x[0] = r_Ns
        for i in range(n_steps):
            x[i + 1] = self.Ad @ x[i] + self.Bd @ u[i]
        return u, x
