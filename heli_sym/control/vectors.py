"""The order of the closed loop's numeric vectors, shared by the symbolic closed loop, the
generated C, the NumPy oracle and the results files.

- ``xp = [q1, q2, q3, q1', q2', q3', xf]`` (``N_XP`` = 7): plant state and the state ``xf`` of
  the q3'' derivative filter;
- the full state ``x = [xp, W1, W2]``, sized by the networks' specification
  (``control.networks.NetworkSpec``: ``n_state``, ``weights(n)``);
- ``pc``: the controller scalars in the order ``CTRL``;
- ``r``: the reference values in the order ``REF``;
- the logged signals of a sample in the order ``AUX``.
"""

from __future__ import annotations

N_XP = 7
CTRL = ("k1", "k2", "gamma1", "gamma2", "Gamma1", "Gamma2", "sigma1", "sigma2", "f1U", "f2U",
        "omega1", "omega2", "r11", "r12", "r21", "r22", "wsign", "adapt", "model_based",
        "tau_f", "q2d_scale", "q1d_phase", "smooth", "smooth_width", "phase_freq", "d_printed", "q2d_periodic")
REF = ("q1d", "dq1d", "ddq1d", "q2d", "dq2d", "ddq2d")
AUX = ("q1d", "dq1d", "ddq1d", "q2d", "dq2d", "ddq2d", "e1", "e2", "s1", "s2", "tau1", "tau2",
       "v1", "v2", "y1", "y2", "ddq3_hat")
