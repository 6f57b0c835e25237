"""ctc-gym: computed-torque control of under-actuated systems in natural coordinates.

Importing the package registers the Gymnasium environments ``CartPoleNatCoord``,
``CartPoleNatCoordResidual``, ``CraneHoistNatCoord`` and ``CraneHoistNatCoordResidual``, each as
``-v1`` (float32 actions, Gymnasium's MuJoCo convention) and ``-v0`` (float64 actions; otherwise
identical). ``gymnasium.make("ctc_gym:CartPoleNatCoord-v1")`` imports it.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.2.0"

#: (id stem, env class, vector entry point) of every system's plain and residual env.
_ENVS = (
    ("CartPoleNatCoord", "ctc_gym.envs.cartpole:CartPoleNatCoordEnv", "ctc_gym.envs.vector:make_vector"),
    (
        "CartPoleNatCoordResidual",
        "ctc_gym.envs.cartpole:CartPoleNatCoordResidualEnv",
        "ctc_gym.envs.vector:make_residual_vector",
    ),
    (
        "CraneHoistNatCoord",
        "ctc_gym.envs.crane:CraneHoistNatCoordEnv",
        "ctc_gym.envs.vector:make_crane_vector",
    ),
    (
        "CraneHoistNatCoordResidual",
        "ctc_gym.envs.crane:CraneHoistNatCoordResidualEnv",
        "ctc_gym.envs.vector:make_crane_residual_vector",
    ),
)
#: The action dtype of each version.
_VERSIONS = {"v0": "float64", "v1": "float32"}

for _stem, _entry, _vec in _ENVS:
    for _version, _dtype in _VERSIONS.items():
        _id = f"{_stem}-{_version}"
        if _id not in registry:
            # No max_episode_steps: the env truncates itself at t = duration, whose step count
            # depends on its own arguments (trajectory duration, controller.h); a fixed count here
            # would cut longer episodes short.
            register(id=_id, entry_point=_entry, vector_entry_point=_vec, kwargs={"action_dtype": _dtype})
