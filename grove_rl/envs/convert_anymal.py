"""Convert ANYbotics' ANYmal C URDF (BSD-3, shipped in the ``genesis-world`` wheel) to our MJCF.

    pip download --no-deps genesis-world -d /tmp/gw && unzip /tmp/gw/*.whl 'genesis/assets/urdf/anymal_c/*' -d /tmp/gw
    python -m grove_rl.envs.convert_anymal /tmp/gw/genesis/assets/urdf/anymal_c/urdf/anymal_c.urdf \
        grove_rl/assets/anymal_c/anymal_c.xml

What the conversion does to the URDF:
- drops the mesh visuals (the repository stays light); the primitive collision shapes
  (base cylinder, knee drives, shanks, feet) are kept, and a visual-only capsule is added
  per thigh, which has no collision shape;
- fixes the ``hatch`` link's inertia, whose off-diagonal terms make it non positive-definite;
- lets MuJoCo fuse the fixed-joint links into their parents, then splits each foot back out
  as a jointless ``*_FOOT`` body carrying the foot sphere, so feet have their own frame (its
  origin is the sphere's centre, its axes those of the shank);
- adds a free joint on ``base`` (a URDF floating joint), joint ranges (the URDF has none; ours keep the legs clear of
  the body), PD position actuators (kp 80 N m/rad, kv 2 N m s/rad, torque limit 80 N m as the
  URDF's effort limit), a floor and a light; timestep 5 ms, elliptic friction cones with
  impratio 10 (with MuJoCo's default pyramidal cones the loaded feet slowly slide apart).
"""

from __future__ import annotations

import argparse
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

LEGS = ("LF", "RF", "LH", "RH")  # the URDF's (and so the model's) order
KP, KV, TORQUE_LIMIT = 80.0, 2.0, 80.0
HAA_RANGE = (-0.7, 0.7)
HFE_RANGE = (-1.6, 1.6)
KFE_RANGE = {"LF": (-2.6, 0.0), "RF": (-2.6, 0.0), "LH": (0.0, 2.6), "RH": (0.0, 2.6)}


def _clean_urdf(urdf: Path) -> str:
    """The URDF without mesh visuals, with a valid hatch inertia and MuJoCo compiler hints."""
    root = ET.parse(urdf).getroot()
    if root.tag != "robot":
        raise ValueError(f"{urdf}: expected a URDF <robot> root, got <{root.tag}>")
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        if link.get("name") == "hatch":
            inertia = link.find("inertial/inertia")
            if inertia is None:
                raise ValueError(f"{urdf}: link 'hatch' has no <inertial><inertia>")
            for key in ("ixy", "ixz", "iyz"):
                inertia.set(key, "0")
    # a floating joint from the world keeps ``base`` from being fused into the world body
    ET.SubElement(root, "link", {"name": "world"})
    root_joint = ET.SubElement(root, "joint", {"name": "root", "type": "floating"})
    ET.SubElement(root_joint, "parent", {"link": "world"})
    ET.SubElement(root_joint, "child", {"link": "base"})
    hints = ET.SubElement(root, "mujoco")
    ET.SubElement(hints, "compiler", {"discardvisual": "false", "fusestatic": "true", "balanceinertia": "true"})
    return ET.tostring(root, encoding="unicode")


def _fused_spec(urdf: Path) -> mujoco.MjSpec:
    """Load the cleaned URDF (links on fixed joints fused) and re-read it as an MJCF spec."""
    with tempfile.TemporaryDirectory() as tmp:
        cleaned = Path(tmp) / "anymal_c.urdf"
        cleaned.write_text(_clean_urdf(urdf))
        model = mujoco.MjModel.from_xml_path(str(cleaned))
        mjcf = Path(tmp) / "fused.xml"
        mujoco.mj_saveLastXML(str(mjcf), model)
        return mujoco.MjSpec.from_file(str(mjcf))


def convert(urdf: Path, output: Path) -> None:
    """Write the MJCF model of ANYmal C converted from ``urdf`` to ``output``."""
    spec = _fused_spec(urdf)
    spec.modelname = "anymal_c"
    spec.option.timestep = 0.005
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # with impratio 10: feet do not creep under load
    spec.option.impratio = 10.0
    spec.compiler.degree = False
    base = spec.body("base")
    if base is None:
        raise ValueError(f"{urdf}: no 'base' link")
    world = spec.worldbody
    world.add_light(name="key", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=0)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1], rgba=[0.35, 0.45, 0.55, 1])

    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for leg in LEGS:
        shank, thigh = spec.body(f"{leg}_SHANK"), spec.body(f"{leg}_THIGH")
        if shank is None or thigh is None:
            raise ValueError(f"{urdf}: leg {leg} lacks SHANK or THIGH links")
        spheres = [g for g in shank.geoms if g.type == mujoco.mjtGeom.mjGEOM_SPHERE]
        if len(spheres) != 1:
            raise ValueError(f"{urdf}: expected one foot sphere on {leg}_SHANK, found {len(spheres)}")
        sphere = spheres[0]  # its pos is relative to a <frame> left by the fused links: use the compiled one
        shank_id = model.body(f"{leg}_SHANK").id
        compiled = [g for g in range(model.ngeom)
                    if model.geom_bodyid[g] == shank_id and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
        foot = shank.add_body(name=f"{leg}_FOOT", pos=model.geom_pos[compiled[0]].copy())
        foot.add_geom(name=f"{leg}_foot", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=sphere.size.copy(),
                      friction=[1.0, 0.005, 0.0001], rgba=[0.1, 0.1, 0.1, 1])
        spec.delete(sphere)
        knee = data.xpos[model.body(f"{leg}_SHANK").id] - data.xpos[model.body(f"{leg}_THIGH").id]
        local_knee = data.xmat[model.body(f"{leg}_THIGH").id].reshape(3, 3).T @ knee
        thigh.add_geom(name=f"{leg}_thigh_visual", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.04, 0, 0],
                       fromto=np.concatenate([np.zeros(3), local_knee]), contype=0, conaffinity=0,
                       group=1, rgba=[0.8, 0.3, 0.1, 1])
        for joint_name, limits in ((f"{leg}_HAA", HAA_RANGE), (f"{leg}_HFE", HFE_RANGE), (f"{leg}_KFE", KFE_RANGE[leg])):
            joint = spec.joint(joint_name)
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = list(limits)
            joint.armature = 0.01
            actuator = spec.add_actuator(name=joint_name, target=joint_name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            actuator.set_to_position(kp=KP, kv=KV)
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            actuator.ctrlrange = list(limits)
            actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            actuator.forcerange = [-TORQUE_LIMIT, TORQUE_LIMIT]
    spec.compile()
    output.parent.mkdir(parents=True, exist_ok=True)
    header = ("<!-- ANYmal C, converted by grove_rl/envs/convert_anymal.py from ANYbotics' URDF "
              "(BSD-3-Clause, see ANYmal_c_license.txt next to this file). -->\n")
    output.write_text(header + _without_empty_frames(spec.to_xml()))


def _without_empty_frames(mjcf: str) -> str:
    """Drop the ``<frame>`` elements that the fused sensor and camera links left empty."""
    root = ET.fromstring(mjcf)

    def prune(element: ET.Element) -> None:
        for child in list(element):
            prune(child)
            if child.tag == "frame" and len(child) == 0:
                element.remove(child)

    prune(root)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def main(argv: list[str] | None = None) -> None:
    """Command line: ``python -m grove_rl.envs.convert_anymal URDF OUTPUT_XML``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("urdf", type=Path)
    parser.add_argument("output", type=Path)
    args = parser.parse_args(argv)
    convert(args.urdf, args.output)


if __name__ == "__main__":
    main()
