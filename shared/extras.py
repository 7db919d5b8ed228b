"""Which install extra brings a missing package: one line instead of "ModuleNotFoundError".

The three commands come with every install, but their dependencies come in extras: ``robot`` on
the companion computer (``make robot-install``), ``offboard`` on the laptop, ``can`` for the CAN
link, ``dev`` for the tests. A laptop command started on the robot (``rhex-codesign optimize``
needs MuJoCo and torch) therefore meets a missing module; ``missing_extra_message`` names the
extra that has it, for ``shared.cli`` to print as the command's one error line.
"""

from __future__ import annotations

DISTRIBUTION = "rhex-codesign"

#: Top-level import name -> the extras that install it (the first is suggested unless the
#: command's own side has another).
EXTRAS_OF_MODULE: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(("numpy", "mujoco", "torch", "botorch", "gpytorch", "scipy", "cma", "dask", "distributed",
                     "trimesh", "manifold3d", "lxml", "matplotlib", "imageio", "imageio_ffmpeg", "tqdm"),
                    ("offboard",)),
    "serial": ("robot", "offboard"),
    "mcap": ("robot", "offboard"),
    "dynamixel_sdk": ("robot",),
    "smbus2": ("robot",),
    "can": ("can",),
    **dict.fromkeys(("pytest", "hypothesis", "jsonschema"), ("dev",)),
}
#: The extra each command's own side installs.
SIDE_OF_PROG = {"rhex-robot": "robot", "rhex-codesign": "offboard", "rhex-hil": "offboard"}


def missing_extra_message(prog: str, module: str | None) -> str | None:
    """``this command needs mujoco, which the 'offboard' extra installs: pip install ...``, or None
    when ``module`` is not a dependency of any extra (then it is a bug, not an install matter)."""
    if not module:
        return None
    top = module.split(".")[0]
    extras = EXTRAS_OF_MODULE.get(top)
    if extras is None:
        return None
    side = SIDE_OF_PROG.get(prog)
    extra = side if side in extras else extras[0]
    return f"this command needs {top}, which comes with the '{extra}' extra: pip install '{DISTRIBUTION}[{extra}]'"
