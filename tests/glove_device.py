"""A third device built only through the device protocol (``exo_gym.devices.Device``): a passive dorsal
spring glove. Two elastic bands run over the back of the finger, from the hand's dorsum to the dorsum of
the middle and of the distal phalanx, held on the dorsum of every phalanx they pass by a ring (a via
point 1.2 radii above the bone axis); flexing the finger stretches them, so they assist extension. No
actuator: the patient alone drives the finger (device control takes one ignored action value).

Stiffness 50 N/m per band [OWN: an order of magnitude of the dynamic splints' elastic cords, a few N over
the ~2 cm of dorsal stretch of a full fist]. Used by tests/test_devices.py and the README's "Extending".
"""

from __future__ import annotations

import mujoco

from exo_gym.devices import Device


class DorsalSpringGlove(Device):
    name = "glove"
    description = "a passive dorsal spring glove (two bands assisting extension; tests/glove_device.py)"
    options = {"band_stiffness": 50.0}
    controls = ("device", "joint")
    BANDS = (("glove_mid", "middle"), ("glove_dist", "distal"))

    def build_key(self) -> tuple:
        return ("glove", float(self.values["band_stiffness"]))

    def add_bodies(self, spec, bodies, hand) -> None:
        fp = hand.params.finger
        hand_body, phalanges = bodies[0], bodies[1:]
        # anchored on the knuckle, half a radius behind the MCP (a band anchored further back would cut across
        # the flexed MCP and shorten instead of stretching)
        hand_body.add_site(name="glove_anchor", pos=[-0.5 * fp.radii[0], 0.0, 1.2 * fp.radii[0]])
        for i, ph in enumerate(phalanges):  # one ring mid-way along each phalanx's dorsum
            ph.add_site(name=f"glove_ring{i}", pos=[0.5 * fp.lengths[i], 0.0, 1.2 * fp.radii[i]])
        for n, (name, _) in enumerate(self.BANDS):  # glove_mid ends at ring 1 (middle), glove_dist at ring 2
            band = spec.add_tendon(name=name)
            band.wrap_site("glove_anchor")
            for i in range(n + 2):
                band.wrap_site(f"glove_ring{i}")
            band.stiffness = [float(self.values["band_stiffness"]), 0.0, 0.0]
            band.damping = [0.05, 0.0, 0.0]  # [OWN] N s/m: ~1e-3 of the stiffness, damps the band, not the motion

    def finalize(self, spec, m1, hand) -> None:
        """Each band is slack below its length with the finger straight (it only pulls once flexed)."""
        d = mujoco.MjData(m1)
        mujoco.mj_fwdPosition(m1, d)  # qpos = 0: the straight finger
        for name, _ in self.BANDS:
            L0 = float(d.ten_length[m1.tendon(name).id])
            spec.tendon(name).springlength = [0.0, L0]  # a dead band below L0: tension only when stretched
