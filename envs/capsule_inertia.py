"""Capsule masses and inertias as the MuJoCo of the paper's runs compiled them (`capsule_inertia="cylinder"`).

MuJoCo's compiler derives a body's mass and inertia from its geoms (`inertiafromgeom`). Until version 2.1.1, for a
capsule it did not integrate the capsule: it took a solid cylinder of the capsule's radius r whose length is the
capsule's cylindrical part extended by r / 2 at each end, 2 h + r for half-length h, at the geom's density (or, for a
geom with a `mass`, that mass). 2.1.1 made capsule inertias exact (the cylinder plus two hemispherical caps, by the
parallel axis theorem). Source: MuJoCo's `doc/changelog.rst`, "Version 2.1.1 (Dec. 16, 2021)", Bug Fixes (github
google-deepmind/mujoco at a7255075, lines 3361-3369: "Computed capsule inertias are now exact ..."). A capsule of
radius r and half-length h weighs rho pi r^2 (2h + r) under the old rule and rho pi r^2 (2h + 4r/3) under the new, so
every capsule robot was lighter in the old MuJoCo.

The paper's runs were made before that change: MuJoCo 2.0 under mujoco-py (github MIMUW-RL/spp-rl at 939f56b:
README.md:15 installs mujoco200, rltoolkit/requirements.txt pins mujoco-py<2.1,>=2.0), and so was the original
safety-gym (mujoco-py 2.0). The masses of the authors' Humanoid, which its observation carries (the last entry of each
body's `cinert`) and their released checkpoints keep as the min and max of those dims, are those of this rule
(tests/test_env_inertia.py, tests/data/authors_humanoid_body_mass.json).

`cylinder_capsule_inertia(spec)` rebuilds that computation from the geoms, with MuJoCo's own compiler: a copy of the
model in which every capsule is replaced by that cylinder (same radius, position, orientation, density or mass) is
compiled, and each body whose inertia comes from its geoms and that has a capsule takes the copy's mass, centre of
mass and principal inertia as its explicit inertial. Nothing else of the model changes: collisions, rendering and
every other body are the capsule model's.
"""

import mujoco
import numpy as np
from gymnasium.error import Error

CAPSULE_INERTIA = ("exact", "cylinder")


class CapsuleInertiaError(Error, ValueError):
    """A bad `capsule_inertia`; a gymnasium error, so that the scripts' make_env reports it in one line."""


def check_capsule_inertia(value):
    """The `capsule_inertia` argument of the envs: "exact" (MuJoCo >= 2.1.1, the default) or "cylinder"."""
    if value not in CAPSULE_INERTIA:
        choices = ", ".join(map(repr, CAPSULE_INERTIA))
        raise CapsuleInertiaError(f"capsule_inertia must be one of {choices}, got {value!r}")
    return value


def _inertia_from_geoms(spec, body):
    """Whether the compiler derives this body's inertia from its geoms."""
    mode = spec.compiler.inertiafromgeom
    if mode == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        return True
    return mode == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO and not body.explicitinertial


def capsule_bodies(spec):
    """Indices of the bodies of `spec` whose inertia the compiler derives from geoms, among them a capsule."""
    return [
        i
        for i, body in enumerate(spec.bodies)
        if i > 0
        and _inertia_from_geoms(spec, body)
        and any(g.type == mujoco.mjtGeom.mjGEOM_CAPSULE for g in body.geoms)
    ]


def cylinder_copy(spec):
    """A copy of `spec` with every capsule (radius r, half-length h) a cylinder of radius r and half-length h + r/2.

    The copy has no `settotalmass`: its masses are the geoms', and the model's own compile scales them once.
    """
    cylinders = spec.copy()
    cylinders.compiler.settotalmass = -1
    for geom in cylinders.geoms:
        if geom.type != mujoco.mjtGeom.mjGEOM_CAPSULE:
            continue
        if geom.typeinertia != mujoco.mjtGeomInertia.mjINERTIA_VOLUME:
            raise ValueError(f"capsule geom {geom.name!r} has shell inertia, which MuJoCo before 2.1.1 did not have")
        radius = geom.size[0]
        geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        if np.isnan(geom.fromto[0]):
            geom.size[1] += radius / 2
        else:  # the half-length is half the distance between the end points: move each out by r/2
            start, end = np.array(geom.fromto[:3]), np.array(geom.fromto[3:])
            axis = (end - start) / np.linalg.norm(end - start)
            geom.fromto = np.concatenate([start - axis * radius / 2, end + axis * radius / 2])
    return cylinders


def take_inertials(spec, model, bodies):
    """Make the inertial of each body in `bodies` (indices) explicit in `spec`, as compiled in `model`.

    Under inertiafromgeom="true" the compiler would override explicit inertials, so the model is switched to "auto",
    which keeps them; but "auto" would also apply a body's own parsed `<inertial>`, which "true" ignores, so there
    every body (not only those in `bodies`) takes its inertial from `model`, where each came from its geoms.
    """
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
        bodies = range(1, len(spec.bodies))
    for i in bodies:
        body = spec.bodies[i]
        body.explicitinertial = True
        body.mass = model.body_mass[i]
        body.ipos = model.body_ipos[i]
        body.iquat = model.body_iquat[i]
        body.inertia = model.body_inertia[i]
        body.fullinertia = np.full(6, np.nan)


def cylinder_capsule_inertia(spec):
    """Give `spec` (a mujoco.MjSpec, changed in place) the capsule inertias of MuJoCo before 2.1.1.

    Returns the names of the bodies whose inertia changes: those whose inertia comes from geoms, among them a
    capsule (empty: the model has no capsule that counts).
    A model with `fusestatic` is refused: the compile merges bodies, so the copy's bodies are not the spec's.
    """
    if spec.compiler.fusestatic:
        raise CapsuleInertiaError('capsule_inertia="cylinder" of a model with fusestatic="true" is not supported')
    bodies = capsule_bodies(spec)
    if bodies:
        take_inertials(spec, cylinder_copy(spec).compile(), bodies)
    return [spec.bodies[i].name for i in bodies]


def compile_model(path, capsule_inertia):
    """The MjModel of the MJCF file `path`: as mujoco.MjModel.from_xml_path for "exact", else from the spec rewritten
    by `cylinder_capsule_inertia`."""
    if check_capsule_inertia(capsule_inertia) == "exact":
        return mujoco.MjModel.from_xml_path(path)
    spec = mujoco.MjSpec.from_file(path)
    cylinder_capsule_inertia(spec)
    return spec.compile()


def simulation(env):
    """(model, data) for a gymnasium MujocoEnv's `_initialize_simulation` under env.capsule_inertia "cylinder": its
    XML compiled by `compile_model`, with the offscreen buffer sized for the env's renderer as gymnasium sizes it."""
    model = compile_model(env.fullpath, env.capsule_inertia)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, env.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, env.height)
    return model, mujoco.MjData(model)
