/* heli-sym sampled-data closed loop: the embedded controller (heli_ctrl.h) sampled every
   T = heli_ctrl_period(s) seconds (HELI_CTRL_DT, or the period given to heli_ctrl_init_period),
   its inputs held over each period on the plant (heli_plant.h, RK4).
   heli_sym/embedded/templates/sampled.h; heli_sym.embedded.sampled drives it (docs/embedded.md). */
#ifndef HELI_SAMPLED_H
#define HELI_SAMPLED_H

#include "heli_ctrl.h"

#define HELI_SAMPLED_NXP 7   /* a logged plant state: q (3), dq (3), the controller's filter state xf */

/* sizeof(heli_ctrl_state), HELI_CTRL_N1, HELI_CTRL_N2, HELI_N_AUX into out[0..3]. */
void heli_sampled_sizes(long long out[4]);

/* Run samples k = k0, ..., k0 + n_samples - 1 (t = k T) of the sampled loop from the
   plant state x (q, dq at t = k0 T; advanced in place) and the controller state s:
   measure x, check it (finite, |q1| <= bounds[0], |q2| <= bounds[1], |dq3| <= bounds[2]),
   heli_ctrl_step, hold tau over the period with heli_plant_hold(p, d_printed, x, tau, T,
   n_sub). Every sample with k % log_every == 0 (log_every > 0; at most log_cap
   of them) is logged: log_t (s), log_xp (7 a row: x as measured and the filter state the step
   used), log_aux (HELI_N_AUX a row: the step's logged signals). counts[0]: samples whose hold was
   completed, counts[1]: rows logged. Returns 0, or 1 (diverged: a state not finite or outside the
   bounds at t = (k0 + counts[0]) T, or the controller refused a measurement). */
int heli_sampled_run(heli_ctrl_state *s, double x[6], long long k0, long long n_samples, int n_sub,
                     const double *p, double d_printed, const double bounds[3], long long log_every,
                     long long log_cap, double *log_t, double *log_xp, double *log_aux, long long counts[2]);

/* The controller's view of the plant state x at its next sample, without advancing s: a copy of
   s (into scratch) takes the sample; xf gets the filter state it used, aux its logged signals
   and w1, w2 (HELI_CTRL_N1, HELI_CTRL_N2 values, may be NULL) the weights it used (those at that
   sample time: the previous sample's update applied). Returns heli_ctrl_step's status. */
int heli_sampled_peek(const heli_ctrl_state *s, heli_ctrl_state *scratch, const double x[6], double *xf,
                      double *aux, double *w1, double *w2);

#endif
