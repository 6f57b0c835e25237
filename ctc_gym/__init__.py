"""ctc-gym: computed-torque control of under-actuated systems in natural coordinates.

Importing the package registers, for every system of the registry (:mod:`ctc_gym.models`), the
Gymnasium environments ``<Stem>NatCoord`` and ``<Stem>NatCoordResidual`` (e.g.
``CartPoleNatCoord-v1``, ``CraneHoistNatCoordResidual-v1``), each with a native vector entry
point: ``-v1`` has float32 actions (Gymnasium's MuJoCo convention), ``-v0`` (where a system has
it) float64 actions and is otherwise identical. ``gymnasium.make("ctc_gym:CartPoleNatCoord-v1")``
imports it. A system of your own: :func:`register_system`; the tools see it through
``--import MODULE`` or an installed package's ``ctc_gym.systems`` entry point
(:mod:`ctc_gym.plugins`).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.2.0"


def register_system(system):
    """Register ``system`` (a :class:`ctc_gym.models.System`) and its Gymnasium ids: the plain
    and residual envs of each of its versions, with their vector entry points. Idempotent for
    the same system; returns the ids."""
    from .envs import classes_of
    from .models.base import register as add

    add(system)
    classes_of(system)
    ids = []
    for residual in (False, True) if system.environments else ():
        name = system.env_name(residual)
        for version in system.versions:
            env_id = f"{name}-{version}"
            ids.append(env_id)
            if env_id not in registry:
                # No max_episode_steps: the env truncates itself at t = duration, whose step count
                # depends on its own arguments (trajectory duration, controller.h).
                register(
                    id=env_id,
                    entry_point=f"ctc_gym.envs.env:{name}Env",
                    vector_entry_point=f"ctc_gym.envs.vector:{name}VectorEnv",
                    # the version fixes the action dtype (ctc_gym.envs.options.take_id_arguments)
                    kwargs={"_version": version},
                )
    return ids


def _register_all() -> None:
    from .models import REGISTRY
    from .plugins import load_entry_points

    for system in list(REGISTRY.values()):
        register_system(system)
    load_entry_points()  # installed packages' systems (the ``ctc_gym.systems`` entry points)


_register_all()
