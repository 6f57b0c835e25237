"""Regenerate docs/figures/render_frame.png: the saturated paper case under the reference policy,
rendered at t = 5.8 s (run from the repository root: ``python docs/render_frame.py``)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from ctc_gym.policies import ComputedTorquePolicy  # noqa: E402

env = gym.make("ctc_gym:CartPoleNatCoord-v1", force_limit=0.3554, render_mode="rgb_array")
policy = ComputedTorquePolicy(env)
obs, _ = env.reset(seed=0)
state, start = None, True
for _ in range(580):
    action, state = policy.predict(obs, state, np.array([start]))
    start = False
    obs, *_ = env.step(action)
os.makedirs("docs/figures", exist_ok=True)
Image.fromarray(env.render()).save("docs/figures/render_frame.png")
print("wrote docs/figures/render_frame.png")
