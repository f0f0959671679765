"""A LeRobot policy as a World Action Model.

``LeRobotWam`` wraps a LeRobot ``PreTrainedPolicy`` (ACT, pi0, SmolVLA, ... anything with
``predict_action_chunk``) so that every tempowam scheme runs it: each model call builds the policy's
input batch from the observation, runs ``predict_action_chunk`` once and hands the whole chunk
[H, D] to the executor, which decides how much of it to execute::

    from lerobot.policies.act.modeling_act import ACTPolicy
    import tempowam
    from tempowam.lerobot import LeRobotWam

    policy = ACTPolicy.from_pretrained("runs/act")             # or built in code
    wam = LeRobotWam(policy, preprocessor=pre, postprocessor=post)   # LeRobot's processor pipelines
    monitor = tempowam.RpmMonitor("monitors/rpm-fastwam-s2", source="own")
    scheme = tempowam.tempowam(monitor, "monitors/rpm-fastwam-s2/calibration.json")
    reports = tempowam.Executor(wam, scheme).run_episodes(env, range(10))

The batch: every ``input_features`` entry of the policy's config is filled from the observation,
``STATE`` and ``ENV`` features from the state vector and ``VISUAL`` ones from the camera frame
(uint8 [H, W, C] -> float32 [1, C, H, W] in [0, 1]), unless ``inputs`` maps a feature to a
function of the observation; ``task`` holds the instruction (language-conditioned policies read
it, others ignore it). ``preprocessor`` / ``postprocessor`` (LeRobot's ``PolicyProcessorPipeline``
objects, or any callables) normalise the batch and unnormalise the chunk, as LeRobot's own
evaluation does. The call's noise seed seeds torch's generator for the call only (under
``torch.random.fork_rng``), so a sampling policy returns the same chunk for the same seed.

A LeRobot policy has no features of its own for the monitor: run the monitor on its own encoder
(``RpmMonitor(..., source="own")``). Policies that stack several past observations
(``n_obs_steps > 1``) are refused: the executor hands the model one observation per call.

torch and lerobot are imported only by this module, not by ``import tempowam``; the set-up installs
them into a virtual environment of their own (``.venv-lerobot``, ``scripts/setup-lerobot.sh``),
since LeRobot pins a torch the project's libtorch does not match.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

import tempowam

__all__ = ["LeRobotWam"]

#: LeRobot's feature types (``lerobot.configs.types.FeatureType``) by name, and where each comes from.
SOURCES = {"STATE": "state", "ENV": "state", "VISUAL": "image"}

Input = Callable[[Any], np.ndarray]


class LeRobotWam:
    """A LeRobot ``PreTrainedPolicy`` behind tempowam's Python model protocol (``infer`` + ``spec``).

    ``inputs`` maps input feature keys to functions of the observation returning the unbatched
    array (overriding the default sources); ``horizon`` is the chunk length when the config has no
    ``chunk_size``; ``execution_horizon`` defaults to the config's ``n_action_steps`` (what Fixed-k
    without ``k`` runs); ``name`` defaults to ``lerobot-<policy type>``.
    """

    def __init__(
        self,
        policy: Any,
        *,
        preprocessor: Callable[[dict], dict] | None = None,
        postprocessor: Callable[[Any], Any] | None = None,
        inputs: Mapping[str, Input] | None = None,
        horizon: int | None = None,
        execution_horizon: int | None = None,
        name: str | None = None,
    ) -> None:
        import torch

        self._torch = torch
        if not callable(getattr(policy, "predict_action_chunk", None)):
            raise TypeError(
                f"{type(policy).__name__} has no predict_action_chunk: LeRobotWam takes a LeRobot "
                "PreTrainedPolicy (lerobot >= 0.4), e.g. ACTPolicy"
            )
        config = policy.config
        n_obs = getattr(config, "n_obs_steps", 1)
        if n_obs != 1:
            raise ValueError(
                f"{type(policy).__name__} stacks n_obs_steps = {n_obs} observations; LeRobotWam hands the "
                "policy one observation per call (configure n_obs_steps = 1)"
            )
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self._inputs = self._input_map(config, dict(inputs or {}))
        action = config.output_features.get("action")
        if action is None:
            raise ValueError(
                f"the policy's output_features have no 'action' (it has {sorted(config.output_features)})"
            )
        action_dim = int(np.prod(action.shape))
        chunk = horizon or getattr(config, "chunk_size", None)
        if chunk is None:
            raise ValueError(
                f"{type(config).__name__} has no chunk_size: pass horizon= (the length of the chunks "
                "its predict_action_chunk returns)"
            )
        execute = execution_horizon or getattr(config, "n_action_steps", None) or chunk
        if not 1 <= execute <= chunk:
            raise ValueError(f"execution_horizon {execute} is outside 1..={chunk} (the chunk length)")
        weights = next(iter(policy.parameters()), None)
        fallback = torch.device(getattr(config, "device", None) or "cpu")
        self.device = weights.device if weights is not None else fallback
        self.spec = tempowam.ModelSpec(
            name or f"lerobot-{getattr(config, 'type', type(policy).__name__)}",
            action_dim=action_dim,
            horizon=int(chunk),
            execution_horizon=int(execute),
        )

    @staticmethod
    def _input_map(config: Any, inputs: dict[str, Input]) -> dict[str, Input]:
        """One function of the observation per input feature of the policy."""
        unknown = sorted(set(inputs) - set(config.input_features))
        if unknown:
            raise ValueError(
                f"inputs names {unknown}, which are not input features of the policy "
                f"(it has {sorted(config.input_features)})"
            )
        out: dict[str, Input] = {}
        for key, feature in config.input_features.items():
            if key in inputs:
                out[key] = inputs[key]
                continue
            kind = getattr(feature.type, "name", str(feature.type))
            source = SOURCES.get(kind)
            if source is None:
                raise ValueError(
                    f"input feature {key!r} has type {kind}, which LeRobotWam cannot fill from an "
                    f"observation: pass inputs={{{key!r}: function of the observation}}"
                )
            out[key] = _state_input(key, tuple(feature.shape)) if source == "state" else _image_input(key)
        return out

    def reset(self) -> None:
        """Clears the policy's queues (and the processors' state) at every episode start."""
        self.policy.reset()
        for processor in (self.preprocessor, self.postprocessor):
            if callable(getattr(processor, "reset", None)):
                processor.reset()

    def infer(self, obs: Any) -> np.ndarray:
        """One ``predict_action_chunk`` on ``obs``: the chunk, float32 [H, D]."""
        torch = self._torch
        batch: dict[str, Any] = {
            key: torch.from_numpy(np.ascontiguousarray(fill(obs))).unsqueeze(0).to(self.device)
            for key, fill in self._inputs.items()
        }
        batch["task"] = [obs.instruction]
        if self.preprocessor is not None:
            batch = self.preprocessor(batch)
        with torch.random.fork_rng(devices=[]), torch.inference_mode():
            torch.manual_seed(obs.seed % 2**63)
            chunk = self.policy.predict_action_chunk(batch)
        if self.postprocessor is not None:
            chunk = self.postprocessor(chunk)
        actions = chunk.detach().to("cpu", torch.float32).numpy()
        want = (1, self.spec.horizon, self.spec.action_dim)
        if actions.shape != want:
            raise ValueError(
                f"{self.spec.name}: predict_action_chunk returned shape {actions.shape}, expected {want} "
                "(batch 1, horizon, action size); pass horizon= if the policy's chunks have another length"
            )
        return actions[0]


def _state_input(key: str, shape: tuple[int, ...]) -> Input:
    def fill(obs: Any) -> np.ndarray:
        state = np.asarray(obs, dtype=np.float32)
        if state.shape != shape:
            raise ValueError(
                f"policy input {key!r} expects shape {shape}, the environment's state has {state.shape}: "
                f"pass inputs={{{key!r}: function of the observation}} to map it"
            )
        return state

    return fill


def _image_input(key: str) -> Input:
    def fill(obs: Any) -> np.ndarray:
        if obs.image is None:
            raise ValueError(
                f"policy input {key!r} is a camera frame, but the environment gives none: use an "
                f"environment with a camera, or pass inputs={{{key!r}: function of the observation}}"
            )
        frame = np.asarray(obs.image)
        if frame.ndim == 2:
            frame = frame[:, :, None]
        return np.transpose(frame, (2, 0, 1)).astype(np.float32) / 255.0

    return fill
