"""``exo-gym export RUN --onnx OUT.onnx``: a trained agent's actor as one ONNX graph, for deployment.

The graph takes the raw observation (float32, shape (batch, obs_size)) and returns the deterministic action
that ``PolicyController.act`` (and SB3's ``predict(..., deterministic=True)``) returns:

* the saved VecNormalize observation statistics are folded in: ``clip((obs - mean) / sqrt(var + eps), +/-clip_obs)``;
* PPO: the Gaussian's mean, clipped to the action bounds; SAC/TD3: the tanh actor, rescaled to the bounds.

A residual agent (``exo_gym.residual``) exports its correction policy: the input is the env's observation
followed by the base controller's action, the output the correction in [-1, 1]; the applied action is
``clip(a_base + scale * output, -1, 1)``, with the base and the scale in the model's metadata (``residual_base``,
``residual_scale``): the base controller (a QP for CMC) runs outside the graph. ``tests/test_export.py`` checks
the graph against SB3 with onnxruntime on 1,000 recorded observations (within 1e-5).

Needs the ``export`` extra (``pip install -e .[export]``: onnx, onnxruntime).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError


def _actor_module(model, vecnorm):
    import torch

    policy = model.policy
    space = model.action_space
    low = torch.as_tensor(space.low, dtype=torch.float32)
    high = torch.as_tensor(space.high, dtype=torch.float32)
    norm = vecnorm is not None and getattr(vecnorm, "norm_obs", True)
    if norm:
        mean = torch.as_tensor(vecnorm.obs_rms.mean, dtype=torch.float32)
        std = torch.sqrt(torch.as_tensor(vecnorm.obs_rms.var, dtype=torch.float32) + float(vecnorm.epsilon))
        clip = float(vecnorm.clip_obs)
    squash = bool(getattr(policy, "squash_output", False))

    class Actor(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.policy = policy

        def forward(self, obs):
            o = obs
            if norm:
                o = torch.clamp((o - mean) / std, -clip, clip)
            a = self.policy._predict(o, deterministic=True)
            if squash:  # SB3's unscale_action
                return low + 0.5 * (a + 1.0) * (high - low)
            return torch.maximum(torch.minimum(a, high), low)

    return Actor().eval()


def export_onnx(run: str | Path, onnx_path: str | Path, opset: int = 17) -> Path:
    """Write the actor of ``run`` (a run/agent folder or model zip) to ``onnx_path``; returns the path."""
    try:
        import onnx
        import torch
    except ImportError as e:  # pragma: no cover - the extra is not installed
        raise ParameterError(f"exporting needs onnx ({e.name} is missing): pip install -e .[export]") from None
    from exo_gym.controllers.policy import PolicyController

    ctrl = PolicyController(run)
    out = Path(onnx_path)
    if out.suffix != ".onnx":
        raise ParameterError(f"onnx={str(out)!r} must end in .onnx")
    if not out.parent.is_dir():
        why = "is not a folder" if out.parent.exists() else "does not exist"
        raise ParameterError(f"onnx={str(out)!r}: folder {str(out.parent)!r} {why}")
    try:
        return _export(ctrl, out, opset, onnx, torch)
    except OSError as e:  # a read-only folder, a folder standing where the file should go, a full disk
        try:
            out.with_name(out.name + ".tmp").unlink(missing_ok=True)
        except OSError:
            pass
        raise ParameterError(f"onnx={str(out)!r} cannot be written: {e.strerror or e}") from None


def _export(ctrl, out: Path, opset: int, onnx, torch) -> Path:
    actor = _actor_module(ctrl.model, ctrl.vecnorm)
    n_obs = int(ctrl.model.observation_space.shape[0])
    dummy = torch.zeros(1, n_obs, dtype=torch.float32)
    tmp = out.with_name(out.name + ".tmp")
    import warnings

    # the TorchScript exporter (dynamo=False): the torch.export one needs onnxscript, one more dependency
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            actor,
            (dummy,),
            str(tmp),
            input_names=["observation"],
            output_names=["action"],
            dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}},
            opset_version=opset,
            dynamo=False,
        )
    m = onnx.load(str(tmp))
    meta = {
        "algo": ctrl.algo,
        "source": str(ctrl.zip),
        "obs_size": str(n_obs),
        "action_size": str(int(ctrl.model.action_space.shape[0])),
        "normalisation": "folded in" if ctrl.vecnorm else "none",
    }
    if ctrl.residual is not None:
        meta |= {"residual_base": ctrl.residual.base_name, "residual_scale": repr(ctrl.residual.scale)}
    from exo_gym.controllers.policy import run_config

    cfg = run_config(ctrl.zip)
    if cfg:
        meta |= {"env": str(cfg.get("env")), "env_kwargs": json.dumps(cfg.get("env_kwargs"), default=str)}
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, str(tmp))
    tmp.replace(out)
    return out


def onnx_actions(onnx_path: str | Path, obs: np.ndarray) -> np.ndarray:
    """Run an exported actor with onnxruntime on observations shaped (n, obs_size)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    return sess.run(["action"], {"observation": np.asarray(obs, dtype=np.float32)})[0]
