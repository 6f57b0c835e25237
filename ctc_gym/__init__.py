"""ctc-gym: computed-torque control of under-actuated systems in natural coordinates.

Importing the package registers the Gymnasium environments ``CartPoleNatCoord-v0``,
``CartPoleNatCoordResidual-v0``, ``CraneHoistNatCoord-v0`` and ``CraneHoistNatCoordResidual-v0``
(``gymnasium.make("ctc_gym:CartPoleNatCoord-v0")`` imports it).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.1"

for _id, _entry, _vec in (
    ("CartPoleNatCoord-v0", "ctc_gym.envs.cartpole:CartPoleNatCoordEnv", "ctc_gym.envs.vector:make_vector"),
    (
        "CartPoleNatCoordResidual-v0",
        "ctc_gym.envs.cartpole:CartPoleNatCoordResidualEnv",
        "ctc_gym.envs.vector:make_residual_vector",
    ),
    (
        "CraneHoistNatCoord-v0",
        "ctc_gym.envs.crane:CraneHoistNatCoordEnv",
        "ctc_gym.envs.vector:make_crane_vector",
    ),
    (
        "CraneHoistNatCoordResidual-v0",
        "ctc_gym.envs.crane:CraneHoistNatCoordResidualEnv",
        "ctc_gym.envs.vector:make_crane_residual_vector",
    ),
):
    if _id not in registry:
        # No max_episode_steps: the env truncates itself at t = duration, whose step count
        # depends on its own arguments (trajectory duration, controller.h); a fixed count here
        # would cut longer episodes short.
        register(id=_id, entry_point=_entry, vector_entry_point=_vec)
