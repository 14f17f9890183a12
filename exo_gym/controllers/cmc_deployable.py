"""``cmc``: the CMC of :mod:`exo_gym.controllers.cmc_qp` as a device could run it, on its own nominal model.

The oracle (``cmc_oracle``, :class:`~exo_gym.controllers.cmc_qp.CMCController`) runs its QP on the plant: the
patient's true activations, impairment and hand, with ideal reserve torques at every joint. This controller
runs the same desired-acceleration law and QP (seed 000 eq. 3) on what the device has:

* **its own model**: the nominal hand (``nominal_subject``, no weakness, no hypertonia, no spasticity) wearing
  the same device, in an MjData of its own;
* **no reserves** (r_max = 0 at every joint): the exotendons are all the device has;
* **a state estimate from the sensors**: :class:`~exo_gym.estimation.ModelObserver` simulates that model over
  each control period with the commands it gave and a nominal patient (``recovery_estimate``, default 0: the
  patient is assumed to add nothing, measured to be the robust choice), and corrects the finger's angles and
  velocities with the link encoders; the links' deflection on their straps is the model's; EMG envelopes
  (``emg_muscles``) replace the nominal patient's activations where the device carries them.

The QP then runs at the observer's state, so with a perfect patient model (``recovery_estimate`` = the true
recovery) it reproduces the reserve-free oracle (Sinusoid-v0, measured: 22.4 / 14.1 / 5.5 deg at recovery 0,
11.6 / 6.6 / 3.8 at 0.15, the oracle without reserves 22.4 / 14.1 / 5.4 and 11.6 / 6.7 / 3.8).

Device control only (in joint control the action drives the patient's muscles: an analysis, use ``cmc_oracle``).
"""

from __future__ import annotations

import numpy as np

from exo_gym.controllers.base import require_tendon_actuation
from exo_gym.controllers.cmc_qp import CMCController
from exo_gym.errors import ParameterError
from exo_gym.estimation import OBSERVER_ALPHA, OBSERVER_BETA, ModelObserver
from exo_gym.tasks import Reference
from exo_gym.view import DeviceView


class _InternalModel:
    """What :class:`CMCController` reads from an env, served from the observer's nominal model and the device's
    view (the reference, the time, the action mapping)."""

    def __init__(self, view: DeviceView, observer: ModelObserver):
        self.view, self.sim, self.impairment = view, observer.sim, observer.impairment
        self.control = view.control
        self.control_dt = view.control_dt
        self.layout = observer.sim.layout
        self.device = view.device
        self._no_reflex = np.zeros(self.layout.n_muscles)

    @property
    def u_max(self) -> float:
        return self.impairment.u_max

    @property
    def ref_q(self):
        return self.view.ref_q

    @property
    def ref_qd(self):
        return self.view.ref_qd

    @property
    def ref_qdd(self):
        return self.view.ref_qdd

    @property
    def control_step(self) -> int:
        return self.view.control_step

    def current_reference(self) -> Reference:
        return self.view.reference

    def controller_entries(self) -> dict:
        return self.view.controller_entries()

    def set_reserves(self, torques_nm) -> None:
        """No reserves: a device has none (r_max = 0, so the QP's are 0)."""

    def stretch_reflex(self) -> np.ndarray:
        return self._no_reflex  # the nominal patient has no spasticity

    def action_from_excitations(self, u) -> np.ndarray:
        return self.view.action_from_excitations(u)


class DeployableCMC(CMCController):
    """CMC on the device's view and its own nominal model (see the module docstring)."""

    name = "cmc"
    tier = "deployable"

    def __init__(
        self,
        recovery_estimate: float = 0.0,
        patient: str = "voluntary",
        observer_alpha: float = OBSERVER_ALPHA,
        observer_beta: float = OBSERVER_BETA,
        **kw,
    ):
        for k in ("r_max_fin", "r_max_exo"):
            if kw.get(k, 0.0) != 0.0:
                raise ParameterError(
                    f"{k}={kw[k]!r}: the deployable cmc has no reserve torques (a device has none); use cmc_oracle"
                )
        kw.pop("r_max_fin", None)
        kw.pop("r_max_exo", None)
        super().__init__(r_max_fin=0.0, r_max_exo=0.0, **kw)
        self._observer_args = dict(recovery_estimate=recovery_estimate, patient=patient, alpha=observer_alpha, beta=observer_beta)
        ModelObserver.check_args(**self._observer_args)

    def reset(self, env) -> None:
        require_tendon_actuation(self.name, env)
        if not isinstance(env, DeviceView):
            raise ParameterError(
                "controller='cmc' is deployable: it runs on the device's view (env.device_view), not on the env; "
                "the analysis CMC on the plant is 'cmc_oracle'"
            )
        if env.control != "device":
            raise ParameterError("controller='cmc' runs in control='device' only; in joint control use 'cmc_oracle' (analysis)")
        self.view = env
        if getattr(self, "observer", None) is not None and self.observer.view is env:
            self.observer.rebind(env)  # the same env's next episode: its model is kept
        else:
            self.observer = ModelObserver(env, **self._observer_args)
        self.observer.reset()
        self.internal = _InternalModel(env, self.observer)
        super().reset(self.internal)

    def act(self, obs, env) -> np.ndarray:
        view = env
        if view.control_step > 0:
            self.observer.update()
        action = super().act(obs, self.internal)  # mj_forward on the observer's model, the QP, no reserves
        self.observer.command(view.control_step, 0.5 * (np.asarray(action, dtype=float) + 1.0))
        return action
