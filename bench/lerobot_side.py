"""LeRobot's side of `bench/lerobot_compare.py`: run by LeRobot's own Python (its venv pins another
torch), it builds `lerobot.policies.diffusion.DiffusionPolicy` at the configuration it is given as
JSON and prints one JSON line: the median train-step time and batch-1 chunk latency.

    $LEROBOT_PYTHON bench/lerobot_side.py '<spec JSON from lerobot_compare.py>'

It imports nothing from this repository but `bench/timing.py`, so it runs under any Python that
has lerobot.
"""

from __future__ import annotations

import json
import sys

from timing import time_training_and_chunk  # bench/ is this script's sys.path[0]


def main() -> None:
    spec = json.loads(sys.argv[1])
    import lerobot
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    torch.set_num_threads(spec["threads"])
    torch.manual_seed(0)
    size, t_o, t_p = spec["image"], spec["obs_steps"], spec["horizon"]
    config = DiffusionConfig(
        n_obs_steps=t_o, horizon=t_p, n_action_steps=spec["action_steps"],
        input_features={"observation.image": PolicyFeature(type=FeatureType.VISUAL, shape=(3, size, size)),
                        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(spec["state_dim"],))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(spec["action_dim"],))},
        vision_backbone="resnet18", pretrained_backbone_weights=None, use_group_norm=True,
        spatial_softmax_num_keypoints=spec["keypoints"], crop_shape=(spec["crop"], spec["crop"]),
        down_dims=tuple(spec["down_dims"]), kernel_size=spec["kernel_size"],
        diffusion_step_embed_dim=spec["step_embed_dim"], noise_scheduler_type="DDIM",
        num_train_timesteps=spec["train_timesteps"], num_inference_steps=spec["inference_steps"],
        device="cpu")
    policy = DiffusionPolicy(config)
    b = spec["batch"]
    batch = {"observation.image": torch.rand(b, t_o, 3, size, size),
             "observation.state": torch.randn(b, t_o, spec["state_dim"]),
             "action": torch.rand(b, t_p, spec["action_dim"]) * 2 - 1,
             "action_is_pad": torch.zeros(b, t_p, dtype=torch.bool)}
    # The chunk the diffusion model samples for one observation (what select_action calls when its
    # action queue runs dry), without the queues' bookkeeping.
    obs = {"observation.images": torch.rand(1, t_o, 1, 3, size, size),
           "observation.state": torch.randn(1, t_o, spec["state_dim"])}
    step, chunk = time_training_and_chunk(policy, lambda: policy.forward(batch)[0],
                                          lambda: policy.diffusion.generate_actions(obs), spec)
    print(json.dumps({"side": "lerobot", "version": lerobot.__version__, "torch": torch.__version__,
                      "threads": torch.get_num_threads(), "train_step_s": step, "chunk_s": chunk,
                      "parameters": sum(p.numel() for p in policy.parameters())}))


if __name__ == "__main__":
    main()
