"""``mcgowan2010``: shortening-induced force depression from the net work of the active muscle.

McGowan, Neptune & Herzog (2010), "A phenomenological model and validation of shortening
induced force depression during muscle contractions", J Biomech 43:449–454 (seed 000; the
seed's text has the prose but not the typeset equations (1)–(6), which are reconstructed
below from that prose, each with its quote).

The model (per muscle; ``W_net > 0`` means net work done *by* the muscle, i.e. shortening):

* Eq. (2): "Instantaneous muscle work (Wi) is the product of instantaneous muscle force (Fi)
  and velocity (vi), and time step (dt)": ``W_i = F_i·(−l̇_i)·Δt_i`` with l̇ the lengthening
  velocity of the table (rectangle rule; ``integration=trapezoid`` averages the power of
  each interval). F is the force of the table, F*, by default (``work_force``).
* Eq. (3): "Net work (Wnet) is the cumulative sum of Wi over the entire time the muscle is
  active and set to zero when the muscle is inactive": active means
  ``A > activation_threshold``; the sum restarts at zero with every active stretch
  (a segment-wise ``np.cumsum``, no loop over frames).
* Eq. (1): "The relationship between ΔFstatic and Wnet is assumed to be linear, with the
  regression coefficient (c= 9.43) determined from Herzog et al. (2000)":
  ``ΔF_static = c_fd·W_net``. The seed prints no units; ΔF_static is a force and W_net a work,
  so c_fd is in N/J = 1/m, the unit in which Kosterina et al. (2013, seed 001) quote the same
  Herzog et al. (2000) cat-soleus data ("Herzog et al. (2000) obtained Khist = 10 m−1").
  Named alternatives: "we repeated the maximal power pedaling simulations with regression
  constants that represented the highest (c = 13.3) and lowest (c = 6.67) possible slopes"
  (``c_fd=highest``, ``c_fd=lowest``; ``c_fd=regression`` is 9.43).
* Depression only: "if Wnet became negative (active stretching), total force depression was
  set to zero" (static and transient both).
* Eqs. (4)–(5), transient: "ΔFtrans was set to zero until initiated by an increase in
  contraction velocity (dv/dt > 0), at which point it was calculated as (4) where A is the
  difference between the current force (including ΔFstatic) and the force at the time when
  ΔFtrans was initiated", and "when active shortening stops, there is a period over which the
  force returns exponentially to a steady state value". Implemented as: the transient starts
  at the **end of an active shortening episode**, the first frame k, active at k and k−1,
  with ``l̇_k ≥ −shortening_speed`` after ``l̇_{k−1} < −shortening_speed`` (with the
  lengthening-positive velocity, the rise of l̇ through the end of shortening is the seed's
  "increase in contraction velocity"; ``shortening_speed`` = 1 mm/s keeps jitter about zero
  from starting episodes). It fires once per episode, so a smooth deceleration, during
  which the velocity rises on every frame, no longer restarts it frame after frame (which had
  held the force at its reference: −276 N on a demo soleus against −20 N of static
  depression, issue 13). At the trigger the reference force ``F_ref`` is the depressed force
  F' of the frame before; the amplitude is ``A(t) = max(0, (F(t) − ΔF_static(t)) − F_ref)``
  and the decay runs from the trigger time t_0::

      ΔF_trans(t) = A(t)·exp(−(t − t_0)/tau),
      tau = tau_transient·(1 + tau_work_gain·ΔF_static(t_0)/F(t_0))

  so F' is continuous at the end of shortening and then recovers towards ``F − ΔF_static``.
  The rate k = 1/tau falls as W_net grows (ΔF_static = c_fd·W_net), as the seed states after
  Corr & Herzog (2005, J Appl Physiol 99:252–260) ("an exponential force recovery rate (k)
  that is also a function of Wnet"; Results 3.1: "a decrease in the rate of force recovery
  ... with increasing length change" and "an increase in rate of force recovery with
  increasing shortening velocity"). The seed gives no formula or numbers for k: the linear
  form, ``tau_transient = 0.2 s`` and ``tau_work_gain = 5`` are our assumptions (of the order
  of the force-redevelopment times after shortening in cat soleus), NOT values fitted or
  quoted from those papers, and should be set from data. The transient is reset when the
  muscle becomes inactive; a new episode's end starts a new transient.
* Eq. (6): "The resulting muscle force (F′) is expressed as the muscle force without force
  depression (F) minus the sum of the static and transient force depression":
  ``F' = F − ΔF_static − ΔF_trans``.

Two uses:

* As a plug-in (activation correction, the same inverse relation as ``kosterina2013``):
  ``dF_mod = −(ΔF_static + ΔF_trans)`` computed with F = F* of the table ("assumed F ≈ F*",
  as seed 001 does), then ``A_mod = A − c·dF_mod/(cos α·F_lv)`` (seed 001 Eqs. 5 and 7),
  clipped to [0, 1]; extra outputs ``dF_static`` and ``dF_transient``.
* In forward simulation (the law itself lives in :mod:`histact.muscle.depression`, re-exported
  here): :func:`force_depression` advances the running state of one or more
  muscles by one time step and returns the depression to subtract from the Hill force;
  :func:`force_depression_series` does the same on a whole trial at once and gives identical
  numbers.
"""

from __future__ import annotations

from histact.muscle.depression import (
    DEFAULT_ACTIVATION_THRESHOLD,
    DEFAULT_C_FD,
    DEFAULT_SHORTENING_SPEED,
    DEFAULT_TAU_TRANSIENT,
    DEFAULT_TAU_WORK_GAIN,
    Depression,
    DepressionSeries,
    DepressionState,
    force_depression,
    force_depression_series,
)
from histact.muscle_table import MuscleTable
from histact.plugins.base import (
    BALANCE,
    INTEGRATION,
    WORK_FORCE,
    WORK_LENGTH,
    HistoryPlugin,
    HistoryResult,
    Parameter,
    ParameterValues,
    correct_activation,
    register,
)

VERSION = "1.0"
CITATION = (
    "McGowan CP, Neptune RR, Herzog W (2010) A phenomenological model and validation of "
    "shortening induced force depression during muscle contractions. J Biomech 43:449-454 "
    "(static depression c*W_net; transient after Corr & "
    "Herzog 2005, J Appl Physiol 99:252-260)"
)
WORK_CONVENTION = (
    "W_net = net work done by the muscle while active (J), > 0 net shortening; reset to 0 "
    "whenever activation <= activation_threshold"
)
C_FD_PRESETS = {"regression": 9.43, "lowest": 6.67, "highest": 13.3}

C_FD = Parameter(
    "c_fd",
    float,
    DEFAULT_C_FD,
    "1/m",
    "static force depression per net shortening work, dF_static = c_fd*W_net (N per J; "
    "Herzog et al. 2000 cat soleus regression 9.43, slopes 6.67 to 13.3)",
    minimum=0.0,
    presets=C_FD_PRESETS,
    per_muscle=True,
)
ACTIVATION_THRESHOLD = Parameter(
    "activation_threshold",
    float,
    DEFAULT_ACTIVATION_THRESHOLD,
    "1",
    "the muscle is active while A > activation_threshold; W_net and the transient reset to "
    "0 otherwise (our default: above static optimization's usual lower bound 0.01)",
    minimum=0.0,
    maximum=1.0,
)
TRANSIENT = Parameter(
    "transient",
    bool,
    True,
    "",
    "include the transient depression after shortening slows or stops",
)
TAU_TRANSIENT = Parameter(
    "tau_transient",
    float,
    DEFAULT_TAU_TRANSIENT,
    "s",
    "time constant of the exponential recovery of the transient depression (assumed value, "
    "not from the paper)",
    minimum=1e-6,
)

TAU_WORK_GAIN = Parameter(
    "tau_work_gain",
    float,
    DEFAULT_TAU_WORK_GAIN,
    "1",
    "growth of the transient's time constant with the static depression at its start: "
    "tau = tau_transient*(1 + gain*dF_static/F) (assumed form and value, not from the paper)",
    minimum=0.0,
)
SHORTENING_SPEED = Parameter(
    "shortening_speed",
    float,
    DEFAULT_SHORTENING_SPEED,
    "m/s",
    "a frame is shortening while the lengthening velocity is below -shortening_speed; the "
    "transient starts where an active shortening episode ends",
    minimum=0.0,
)

PARAMETERS = (
    C_FD,
    ACTIVATION_THRESHOLD,
    TRANSIENT,
    TAU_TRANSIENT,
    TAU_WORK_GAIN,
    SHORTENING_SPEED,
    BALANCE,
    WORK_LENGTH,
    WORK_FORCE,
    INTEGRATION,
)


# --------------------------------------------------------------------------- the plug-in


def run(table: MuscleTable, params: ParameterValues) -> HistoryResult:
    """Static + transient depression on a whole trial, absorbed by the activation (seed 001
    Eqs. 5 and 7 with ``dF_mod = −(ΔF_static + ΔF_trans)``)."""
    velocity = table.fiber_velocity if params["work_length"] == "fiber" else table.mt_velocity
    if params["work_force"] == "total":
        work_force = table.force
    else:
        work_force = table.activation * table.f_lv * table.cos_alpha
    series = force_depression_series(
        table.time,
        table.activation,
        velocity,
        table.force,
        work_force=work_force,
        c_fd=params.per_muscle("c_fd", table.muscles),
        activation_threshold=params["activation_threshold"],
        tau_transient=params["tau_transient"],
        transient=params["transient"],
        integration=params["integration"],
        shortening_speed=params["shortening_speed"],
        tau_work_gain=params["tau_work_gain"],
    )
    dF_mod = 0.0 - series.total  # "0.0 -" writes zeros as 0.0, not -0.0
    correction = correct_activation(table, dF_mod, params["c"])
    return HistoryResult(
        plugin=PLUGIN.name,
        version=VERSION,
        time=table.time,
        muscles=table.muscles,
        activation_mod=correction.activation_mod,
        dF_mod=dF_mod,
        work=series.net_work,
        force_total=correction.force_total,
        clip_fraction=correction.clip_fraction(table.muscles),
        params=params.as_dict(),
        work_convention=WORK_CONVENTION,
        extras={"dF_static": 0.0 - series.static, "dF_transient": 0.0 - series.transient},
    )


PLUGIN = register(
    HistoryPlugin(
        name="mcgowan2010",
        version=VERSION,
        citation=CITATION,
        summary=(
            "shortening-induced force depression c_fd*W_net (W_net: net work while active, "
            "depression only) plus an exponentially recovering transient, absorbed by the "
            "activation like kosterina2013"
        ),
        parameters=PARAMETERS,
        function=run,
    )
)

__all__ = [
    "PLUGIN",
    "Depression",
    "DepressionSeries",
    "DepressionState",
    "force_depression",
    "force_depression_series",
    "run",
]
