"""NMTF+: the coupled time-fuel problem re-solved on a shrinking horizon, with one period of modelled latency.

The law (``law = 1`` of the controller FMU), as pure functions over an immutable :class:`PlusState`:

1. **First plan**, at initialisation (the target is a parameter, known before the motion): the coupled problem
   of ``plan.py`` from the measured state, from several starts (time-scaled straight lines in joint space of
   different durations), the cheapest converged plan kept. Its wall time is the user's dead time.
2. **Applying a plan**: at each sample t_s the torque is the plan's torque averaged over [t_s, t_s + dt]
   (the plan's intervals need not line up with the samples).
3. **Re-plans** every ``replan_period`` P: at t_k the controller predicts, with its model, the state at
   t_k + P under the torques it will apply until then, and solves from that state; the new plan applies from
   t_k + P. The latency is one period whatever the wall time, so a run is deterministic. A solve that does not
   converge within ``max_iter`` iterations is tried again at once from a straight line with the first plan's
   budget; where that fails too the re-plan is counted as missed and the law keeps what it applies (a plan
   still watched by the guard, or the paper's law). Re-planning stops once less than ``min_horizon`` would
   remain.
4. **Payload estimate**: the dynamics are affine in the payload mass m (at the believed offset):
   u = tau_0(q, q', q'') + m b(q, q', q''). Over every sample interval the torque held is known and the
   motion measured (q'' from the difference of velocities, q and q' at the midpoint), so m is the weighted
   least-squares fit of all intervals up to the hand-off, clipped to the arm's accepted range. Re-plans,
   predictions and the hand-off use the model with the estimate.
5. **Hand-off**: when the plan ends, every joint goes to the project's PI stage (``pi.py``), bumplessly from
   the holding torque at the target.
6. **Input delay**: a parallel (Jacobi) master such as libcosim holds each output one sample later than it
   was computed. With ``input_delay = 1`` the law outputs at t the plan's torque for [t + dt, t + 2 dt], and
   the estimator and the prediction pair every interval with the torque the plant really held over it.
7. **Never a stale plan**: at every sample the measured state is compared with the state the applied plan
   predicts for now (at the first sample: the state the first plan was made from). The departure's worth is its
   first-order effect on the plan's cost, sum_i |dJ/dx_i| |dx_i| with the costates the solver returns
   (:func:`deviation_cost`). Past ``stale_tolerance`` (1 %) of the plan's J the law acts on the measured state
   at once: it predicts, on its model, the state one period on under four feedback actions (:data:`ACTIONS`:
   keep the plan; the brake, which decelerates every joint with gravity compensated; the paper's law, pure state
   feedback from the measured state; the tracker, computed torque along a straight line from the measured state
   to the target, which starts the move the way a plan would), re-plans from each, and takes the action
   whose cost over the period plus the new plan's J is lowest; the new plan applies one period later, as every
   plan does. Where none converges the paper's law is in charge until a plan does; a brake or a tracker whose
   next re-plan fails hands over to it too, so the arm never waits away from its target. The re-plan a surprise
   asks for is not restarted by the next sample's surprise (one solve at a time).
8. **A model that does not predict the arm**: where the plan a surprise asked for is itself missed at its first
   sample, ``distrust_after`` (3) times in a row, the departures are not a passing event (a 20 ms dropout gives at
   most two) but the model's: an unmodelled drive (friction, motor inertia, lag, encoders) or a lasting fault. The
   law then stops planning and the paper's law, pure state feedback that needs no prediction, finishes the move
   (logged as a warning by the FMU). Without this, on ``puma560_like`` the guard fired every period to the end
   and the arm stuck short of its target.
9. **An actuator lag the model knows** (``model_drive.time_constant``, the FMU's ``model.actuator.time_constant``):
   the plans do not hold the lag (three more states a stage; a lag of 1 ms against moves of 90-500 ms), but
   everything that predicts does, with the plant's own solution of T u_a' = u - u_a (``puma_plant.drive.lagged``)
   from the applied torque the law keeps from its own outputs: the state one period on (the re-plans' start),
   the torque the estimator pairs with each interval, and the guard's reference, which is the applied plan
   followed sample by sample through the lag from its start (``PlusState.shadow``) instead of the plan's own
   nodes. Without it the guard reads the lag's lost impulse at every switch (about u_max T) as a departure: on
   ``puma560_like``'s 1 ms lag, case III had 3 surprises and cost 144.4 N m s; told, none and 140.9.

The code, from the ground up: ``state`` (the settings, the hidden state, the context that holds the models and the
solvers), ``planning`` (the first plan and the re-plans), ``estimate`` (the payload), ``actions`` (what the arm
does over a period: the plan, the brake, the tracker, the paper's law, and where each leaves it on the model),
``guard`` (never a stale plan: the departure's worth and the surprise) and ``sample`` (:func:`step`, one sample).
"""

from .actions import ACTIONS, TRACK_FACTOR, Output, brake, line_from, predicted, track
from .estimate import EXCITATION_MIN, NEAR_STOP
from .guard import deviation_cost
from .planning import (
    LAM_CONVERGES_MAX,
    RANGE_MARGIN,
    STARTS,
    bang_time,
    first_plan,
    no_plan_reason,
    resampled,
    straight_guess,
)
from .sample import HANDOFF_TOLERANCE, step
from .state import DEFAULTS, Line, PlusConfig, PlusContext, PlusState, Vec3, make_context, replan_samples

__all__ = ["ACTIONS", "DEFAULTS", "EXCITATION_MIN", "HANDOFF_TOLERANCE", "LAM_CONVERGES_MAX", "NEAR_STOP",
           "RANGE_MARGIN", "STARTS", "TRACK_FACTOR", "Line", "Output", "PlusConfig", "PlusContext", "PlusState",
           "Vec3", "bang_time", "brake", "deviation_cost", "first_plan", "line_from", "make_context", "no_plan_reason",
           "predicted", "replan_samples", "resampled", "step", "straight_guess", "track"]
