"""Simulation assets built offline from packages: the UR5 (rtb-data's xacro + meshes) with a gripper,
and the procedural table-top objects (bowls, plate, boxes) that pybullet_data lacks.

The UR5 is the UR5 of ``ur_description`` as shipped by ``rtb-data==1.1.0``
(``xacro/ur_description/urdf/ur5_robot.urdf.xacro``): the real kinematics
(d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m) and the
real visual (COLLADA) and collision (STL) meshes. ``$(find ur_description)`` is a ROS lookup; it is
substituted with the package path so plain ``xacro`` expands the macros without ROS.

A parallel gripper is appended at ``tool0``: a palm and two prismatic fingers whose opening range
is the configured gripper's (default 0–85 mm, a Robotiq 2F-85). The link ``tcp`` sits between the
finger pads.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from ..errors import DependencyMissing

#: Distance from ``tool0`` to the tool centre point between the finger pads (metres, along tool z).
PALM_LENGTH = 0.045
FINGER_LENGTH = 0.055
TCP_OFFSET = PALM_LENGTH + FINGER_LENGTH - 0.02


def _ur_description_dir() -> Path:
    try:
        import rtbdata
    except ImportError as exc:
        raise DependencyMissing("the UR5 model needs rtb-data: pip install 'rtb-data==1.1.0'") from exc
    path = Path(rtbdata.__file__).parent / "xacro" / "ur_description"
    if not (path / "urdf" / "ur5_robot.urdf.xacro").exists():
        raise DependencyMissing(f"rtb-data at {path} has no UR5 xacro; install rtb-data==1.1.0")
    return path


def _gripper_xml(max_opening: float) -> str:
    half = max_opening / 2.0
    finger_z = PALM_LENGTH + FINGER_LENGTH / 2.0
    pad = 0.012  # finger thickness along the closing axis

    def box_link(name: str, mass: float, inertia: float, xyz: str, size: str, rgba: str) -> str:
        geometry = f'<origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry>'
        return f"""
  <link name="{name}">
    <inertial><mass value="{mass}"/><inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial>
    <visual>{geometry}<material name="{name}"><color rgba="{rgba}"/></material></visual>
    <collision>{geometry}</collision>
  </link>"""

    def finger(side: str, sign: int) -> str:
        link = box_link(f"{side}_finger", 0.05, 1e-5, f"0 {sign * pad / 2} {finger_z}",
                        f"0.022 {pad} {FINGER_LENGTH}", "0.15 0.15 0.15 1")
        return link + f"""
  <joint name="{side}_finger_joint" type="prismatic">
    <parent link="tool0"/><child link="{side}_finger"/>
    <axis xyz="0 {sign} 0"/><limit lower="0" upper="{half}" effort="100" velocity="0.2"/>
  </joint>"""

    palm = box_link("gripper_palm", 0.3, 1e-4, f"0 0 {PALM_LENGTH / 2}",
                    f"0.05 {max_opening + 0.03} {PALM_LENGTH}", "0.25 0.25 0.28 1")
    return f"""{palm}
  <joint name="palm_joint" type="fixed"><parent link="tool0"/><child link="gripper_palm"/></joint>
  {finger("left", 1)}
  {finger("right", -1)}
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="tool0"/><child link="tcp"/><origin xyz="0 0 {TCP_OFFSET}"/></joint>
"""


def build_ur5_urdf(max_opening: float = 0.085, cache_dir: str | os.PathLike | None = None) -> Path:
    """Expand the UR5 xacro, point its meshes at the package, append the gripper; return the URDF path.

    The result is cached (keyed by the gripper opening) so the ~0.3 s xacro expansion runs once.
    """
    try:
        import xacro
    except ImportError as exc:
        raise DependencyMissing("the UR5 model needs xacro: pip install xacro") from exc
    source = _ur_description_dir()
    cache = Path(cache_dir or Path(tempfile.gettempdir()) / "nvp-hri-assets")
    key = hashlib.sha1(f"{source}|{max_opening:.4f}|{TCP_OFFSET}|v3".encode()).hexdigest()[:12]
    out = cache / f"ur5_gripper_{key}.urdf"
    if out.exists():
        return out
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for f in (source / "urdf").glob("*.xacro"):
            text = f.read_text().replace("$(find ur_description)/urdf", tmp)
            Path(tmp, f.name).write_text(text)
        doc = xacro.process_file(str(Path(tmp, "ur5_robot.urdf.xacro")))
        urdf = doc.toprettyxml(indent="  ")
    urdf = urdf.replace("package://ur_description", str(source))
    # Gazebo plugins and transmissions mean nothing to PyBullet; drop them to keep the file lean.
    urdf = re.sub(r"<gazebo.*?</gazebo>", "", urdf, flags=re.S)
    urdf = re.sub(r"<transmission.*?</transmission>", "", urdf, flags=re.S)
    urdf = urdf.replace("</robot>", _gripper_xml(max_opening) + "\n</robot>")
    fd, tmp_path = tempfile.mkstemp(dir=cache, suffix=".urdf")
    with os.fdopen(fd, "w") as fh:
        fh.write(urdf)
    shutil.move(tmp_path, out)  # atomic, so parallel test workers never read a half-written file
    return out
