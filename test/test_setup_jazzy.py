"""`./sf deps` on a simulated ROS 2 Jazzy install keeps the system's numpy 1.x.

On Ubuntu Noble, Jazzy's Python lives beside the system's numpy 1.26 and the system's compiled
packages built against it (python3-matplotlib 3.6.3 and others). The simulation:

- a "system" Python: a copy of this interpreter with a site-packages of its own, holding
  numpy 1.26.4, matplotlib 3.6.3 (Noble's versions, wheels built against numpy 1.x) and the
  ROS wheels pinned in requirements.lock. A venv cannot play that part: a venv made from a
  venv's interpreter sees the base interpreter's site-packages, not the first venv's;
- a fake Jazzy root whose setup.bash puts that Python first on PATH and its ROS libraries on
  LD_LIBRARY_PATH, as /opt/ros/jazzy/setup.bash does for the real install;
- a workspace with copies of `sf` and the requirements files, whose .venv was made the way
  `./sf setup` made it before (numpy 2 of its own), and `SF_JAZZY_ROOT=<fake root> ./sf deps`.

Needs PyPI (a few hundred MB of wheels) and takes about three minutes; everything, pip's cache
included, lives in a temporary directory that is removed afterwards.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

WORKSPACE = Path(__file__).resolve().parents[1]
NOBLE_NUMPY = "1.26.4"  # Ubuntu Noble's python3-numpy
NOBLE_MATPLOTLIB = "3.6.3"  # Ubuntu Noble's python3-matplotlib, built against numpy 1.x
NUMPY_2 = "2.4.6"  # what requirements.lock pins, and what the old recipe put in .venv
PIP_TIMEOUT_S = 900.0  # failure guard for one install step

# What the checks import and print, run by the workspace's .venv in the Jazzy environment.
PROBE = """
import io, json
import numpy, matplotlib
matplotlib.use("Agg")
from matplotlib.figure import Figure
import mcap.writer, pybullet, rclpy, rosbags.rosbag2
from geometry_msgs.msg import PoseWithCovariance
from rclpy.serialization import deserialize_message, serialize_message

message = PoseWithCovariance()
message.covariance = numpy.arange(36.0)
message.pose.position.x = 1.5
back = deserialize_message(serialize_message(message), PoseWithCovariance)
figure = Figure()
figure.add_subplot().plot([0.0, 1.0], [1.0, 0.0])
png = io.BytesIO()
figure.savefig(png, format="png")
client = pybullet.connect(pybullet.DIRECT)
image = pybullet.getCameraImage(4, 3, physicsClientId=client)[2]
pybullet.disconnect(client)
print(json.dumps({
    "numpy": [numpy.__version__, numpy.__file__],
    "matplotlib": [matplotlib.__version__, matplotlib.__file__],
    "covariance": back.covariance.tolist(),
    "position_x": back.pose.position.x,
    "png_signature": png.getvalue()[:8].hex(),
    "camera_image": [type(image).__name__, list(numpy.shape(image))],
}))
"""


@dataclass
class JazzySimulation:
    """Paths of the simulation and what its steps printed."""

    system_site: Path
    jazzy: Path
    venv: Path
    old_recipe_import: subprocess.CompletedProcess[str]
    sf_deps: subprocess.CompletedProcess[str]


def _clean_env(tmp: Path) -> dict[str, str]:
    """A login shell's environment: no venv, no ROS, no workspace; pip's cache under tmp."""
    env = {key: value for key, value in os.environ.items() if key.startswith("PIP_")}
    env.update(
        HOME=os.environ.get("HOME", str(tmp)),
        PATH="/usr/local/bin:/usr/bin:/bin",
        LANG="C.UTF-8",
        PIP_CACHE_DIR=str(tmp / "pip-cache"),
        PIP_DISABLE_PIP_VERSION_CHECK="1",
    )
    return env


def _run(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["nice", "-n", "10", *args],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=PIP_TIMEOUT_S,
        check=False,
    )


def _checked(result: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert result.returncode == 0, f"{result.args} failed:\n{result.stdout}\n{result.stderr}"
    return result


def _system_python(root: Path) -> Path:
    """A copy of this interpreter (stdlib linked) whose site-packages is root's own."""
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    base = Path(sys.base_prefix)
    executable = base / "bin" / version
    stdlib = Path(sysconfig.get_paths()["stdlib"])  # the base interpreter's, also in a venv
    assert executable.is_file(), f"no base interpreter at {executable}"
    (root / "bin").mkdir(parents=True)
    (root / "lib" / version / "site-packages").mkdir(parents=True)
    shutil.copy2(executable, root / "bin" / version)
    (root / "bin" / "python3").symlink_to(version)
    for entry in stdlib.iterdir():
        if entry.name != "site-packages":
            (root / "lib" / version / entry.name).symlink_to(entry)
    for library in (base / "lib").glob("libpython*.so*"):
        (root / "lib" / library.name).symlink_to(library)
    return root / "bin" / "python3"


def _install_system_packages(python: Path, tmp: Path, env: dict[str, str]) -> None:
    """Noble's numpy and matplotlib plus the locked ROS wheels, into the system site."""
    lock = (WORKSPACE / "requirements.lock").read_text().splitlines()
    pins = [line for line in lock if line and not line.startswith("#")]
    ros = [line for line in pins if line.startswith("ros-")]
    others = [line for line in pins if not line.startswith(("ros-", "numpy==", "matplotlib=="))]
    (tmp / "system-requirements.txt").write_text("\n".join(ros) + "\n")
    (tmp / "system-constraints.txt").write_text("\n".join(others) + "\n")
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet"]
    _checked(
        _run(
            [
                *pip,
                f"numpy=={NOBLE_NUMPY}",
                f"matplotlib=={NOBLE_MATPLOTLIB}",
                "-r",
                str(tmp / "system-requirements.txt"),
                "-c",
                str(tmp / "system-constraints.txt"),
            ],
            env,
            tmp,
        )
    )


def _fake_jazzy(root: Path, system: Path, site: Path) -> Path:
    """A setup.bash that makes the system Python and its ROS libraries the environment's."""
    libraries = [str(system / "lib"), *sorted(str(d) for d in site.glob("ros_*.libs"))]
    root.mkdir()
    (root / "setup.bash").write_text(
        "export ROS_DISTRO=jazzy\n"
        f'export PATH="{system / "bin"}:$PATH"\n'
        f'export AMENT_PREFIX_PATH="{system}"\n'
        f'export LD_LIBRARY_PATH="{":".join(libraries)}:${{LD_LIBRARY_PATH:-}}"\n'
    )
    return root


def _in_jazzy(
    jazzy: Path, venv: Path, code: str, env: dict[str, str]
) -> subprocess.CompletedProcess[str]:
    """Run python code with venv's interpreter in a shell that sourced jazzy's setup.bash."""
    script = f'source "{jazzy}/setup.bash" && source "{venv}/bin/activate" && python -c "$0"'
    return _run(["bash", "-c", script, code], env, venv.parent)


@pytest.fixture(scope="module")
def simulation() -> Iterator[JazzySimulation]:
    with tempfile.TemporaryDirectory(prefix="sf-jazzy-") as tmp_name:
        tmp = Path(tmp_name)
        env = _clean_env(tmp)
        python = _system_python(tmp / "system")
        site = next((tmp / "system" / "lib").glob("python3*/site-packages"))
        _install_system_packages(python, tmp, env)
        jazzy = _fake_jazzy(tmp / "jazzy", tmp / "system", site)

        workspace = tmp / "workspace"
        workspace.mkdir()
        for file_name in ("sf", "requirements.in", "requirements.lock"):
            shutil.copy2(WORKSPACE / file_name, workspace / file_name)
        venv = workspace / ".venv"
        # The old recipe: a venv that sees the system, with requirements.lock's numpy 2.
        source = f'source "{jazzy}/setup.bash"'
        make_venv = f'{source} && python3 -m venv --system-site-packages "{venv}"'
        _checked(_run(["bash", "-c", make_venv], env, workspace))
        _checked(_run([str(venv / "bin" / "pip"), "install", "-q", f"numpy=={NUMPY_2}"], env, tmp))
        old = _in_jazzy(jazzy, venv, "import matplotlib.pyplot", env)

        sf_env = dict(env, SF_JAZZY_ROOT=str(jazzy))
        deps = _checked(_run(["./sf", "deps"], sf_env, workspace))
        yield JazzySimulation(site, jazzy, venv, old, deps)


def test_a_numpy_2_in_the_venv_breaks_the_systems_matplotlib(simulation: JazzySimulation) -> None:
    old = simulation.old_recipe_import
    assert old.returncode != 0, "matplotlib 3.6.3 imported under numpy 2: simulation too lax"
    assert "ImportError" in old.stderr, old.stderr
    assert "numpy" in old.stderr, old.stderr


def test_sf_deps_replaces_a_venv_with_a_numpy_of_its_own(simulation: JazzySimulation) -> None:
    assert "installing only what Jazzy lacks" in simulation.sf_deps.stderr
    assert "has a numpy of its own" in simulation.sf_deps.stderr, simulation.sf_deps.stderr
    pip = [str(simulation.venv / "bin" / "pip"), "list", "--local", "--format=json"]
    listed = _checked(_run(pip, _clean_env(simulation.venv.parent), simulation.venv.parent))
    own = {entry["name"].lower() for entry in json.loads(listed.stdout)}
    assert "numpy" not in own
    assert "matplotlib" not in own  # the system has one: not installed again
    assert {"pybullet", "rosbags", "mcap", "pytest"} <= own  # what the system lacks


def test_venv_runs_ros_messages_matplotlib_and_pybullet_on_the_systems_numpy(
    simulation: JazzySimulation,
) -> None:
    env = _clean_env(simulation.venv.parent)
    probe = _checked(_in_jazzy(simulation.jazzy, simulation.venv, PROBE, env))
    seen = json.loads(probe.stdout.strip().splitlines()[-1])
    site = str(simulation.system_site)
    assert seen["numpy"][0] == NOBLE_NUMPY
    assert seen["numpy"][1].startswith(site)  # the system's, not one of the venv's
    assert seen["matplotlib"][0] == NOBLE_MATPLOTLIB
    assert seen["matplotlib"][1].startswith(site)
    assert seen["covariance"] == [float(i) for i in range(36)]
    assert seen["position_x"] == 1.5
    assert seen["png_signature"] == b"\x89PNG\r\n\x1a\n".hex()
    assert seen["camera_image"] == ["ndarray", [3, 4, 4]]
