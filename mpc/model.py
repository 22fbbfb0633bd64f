"""Prediction model of the MPC: eq. (5)-(12) and (30)-(33) of the paper.

The state is the paper's x = [r_x, v_x, r_y, v_y, r_z, v_z] (eq. 5), the input
u = f/m - [0, 0, g] (eq. 4) and the output y = [r_x, r_y, r_z] (eq. 8-9).
"""

from __future__ import annotations

import numpy as np

from quadmpc.errors import ConfigError


def discrete_model(ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of eq. (5)-(9): eq. (10)-(12).

    The paper says "Euler" but prints Bd with Ts^2/2 = 0.00125 ~ 0.0013 (decision 1):
    this is the exact ZOH result for the double integrator, which is what we compute.

    Parameters
    ----------
    ts : float
        Sample time Ts [s], > 0.

    Returns
    -------
    Ad : (6, 6) array, Bd : (6, 3) array, Cd : (3, 6) array
    """
    ts = float(ts)
    if not np.isfinite(ts) or ts <= 0.0:
        raise ConfigError(f"ts must be a finite number > 0 s, got {ts}")
    a = np.array([[1.0, ts], [0.0, 1.0]])
    b = np.array([[0.5 * ts * ts], [ts]])
    eye3 = np.eye(3)
    Ad = np.kron(eye3, a)
    Bd = np.kron(eye3, b)
    Cd = np.kron(eye3, np.array([[1.0, 0.0]]))
    return Ad, Bd, Cd


def incremental_model(
    Ad: np.ndarray, Bd: np.ndarray, Cd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Incremental-input (velocity-form) model of eq. (30).

    xi(k) = [Delta x(k); y(k)], xi(k+1) = A_t xi(k) + B_t Delta u(k), y(k) = C_t xi(k), with
    A_t = [[Ad, 0], [Cd Ad, I]], B_t = [Bd; Cd Bd], C_t = [0, I].

    Returns
    -------
    A_t : (n+p, n+p), B_t : (n+p, m), C_t : (p, n+p) arrays (9x9, 9x3, 3x9 for the paper).
    """
    Ad, Bd, Cd = (np.asarray(z, dtype=float) for z in (Ad, Bd, Cd))
    n = Bd.shape[0]
    p = Cd.shape[0]
    if Ad.shape != (n, n) or Cd.shape != (p, n):
        raise ConfigError(f"shapes of Ad {Ad.shape}, Bd {Bd.shape}, Cd {Cd.shape} do not agree")
    A_t = np.block([[Ad, np.zeros((n, p))], [Cd @ Ad, np.eye(p)]])
    B_t = np.vstack([Bd, Cd @ Bd])
    C_t = np.hstack([np.zeros((p, n)), np.eye(p)])
    return A_t, B_t, C_t


def prediction_matrices(
    A_t: np.ndarray, B_t: np.ndarray, C_t: np.ndarray, N: int, M: int
) -> tuple[np.ndarray, np.ndarray]:
    """Prediction matrices of eq. (31)-(33): y_N = G Delta u_M + Phi xi(k).

    G (eq. 32) is block lower-triangular Toeplitz in C_t A_t^i B_t; beyond the control
    horizon the input is held (Delta u = 0), so block column j of G holds
    C_t A_t^(i-j) B_t for i >= j. Phi (eq. 33) stacks C_t A_t^i for i = 1..N, so that
    F = Phi @ xi(k).

    Parameters
    ----------
    N, M : int
        Prediction and control horizons, N >= M >= 1.

    Returns
    -------
    G : (p N, m M) array, Phi : (p N, n+p) array
    """
    if int(M) != M or int(N) != N or M < 1 or N < M:
        raise ConfigError(f"horizons must satisfy N >= M >= 1, got N = {N}, M = {M}")
    N, M = int(N), int(M)
    A_t, B_t, C_t = (np.asarray(z, dtype=float) for z in (A_t, B_t, C_t))
    p, m = C_t.shape[0], B_t.shape[1]
    # markov[i] = C_t A_t^i B_t and Phi block i = C_t A_t^(i+1), for i = 0..N-1
    markov = np.empty((N, p, m))
    Phi = np.empty((N * p, A_t.shape[0]))
    CA = C_t.copy()
    for i in range(N):
        markov[i] = CA @ B_t
        CA = CA @ A_t
        Phi[i * p : (i + 1) * p] = CA
    G = np.zeros((N * p, M * m))
    for j in range(M):
        for i in range(j, N):
            G[i * p : (i + 1) * p, j * m : (j + 1) * m] = markov[i - j]
    return G, Phi
