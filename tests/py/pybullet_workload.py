"""The generation workload of `sport-viz bench --pybullet`, run in PyBullet (the paper's
simulator) for a side-by-side figure. Reads the jobs sport-viz exported (JSON) and, per
instance, does what sport-viz does: settle the initial scene, render depth and segmentation
(TinyRenderer, CPU), then place the movable object at its goal and run the settle check.
Same collision shapes (boxes; cylinders for round objects and library-mesh proxies), density,
friction, time step and rest rule. PyBullet renders those collision shapes (no visual meshes are
loaded), so its render is cheaper than sport-viz's ray cast of the full meshes.

usage: pybullet_workload.py JOBS.json   -> prints {"seconds": .., "instances": .., "realistic": ..}
"""
import json
import math
import sys
import time

import pybullet as p

DT = 1.0 / 60.0
MAX_STEPS = 150
HOLD = 15
DENSITY = 400.0
FRICTION = 0.8


def quat(q):
    return [q[0], q[1], q[2], q[3]]


def rotate(q, v):
    m = p.getMatrixFromQuaternion(q)
    return [m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2], m[6] * v[0] + m[7] * v[1] + m[8] * v[2]]


def body(shape, pose):
    kind = shape["kind"]
    if kind == "box":
        sx, sy, sz = shape["size_m"]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], collisionFramePosition=[0, 0, sz / 2])
        volume = sx * sy * sz
    else:
        r, h = shape["radius_m"], shape["height_m"]
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=h, collisionFramePosition=[0, 0, h / 2])
        volume = math.pi * r * r * h
    b = p.createMultiBody(baseMass=DENSITY * volume, baseCollisionShapeIndex=col,
                          basePosition=pose["translation_m"], baseOrientation=quat(pose["rotation_xyzw"]))
    p.changeDynamics(b, -1, lateralFriction=FRICTION, restitution=0.0)
    return b


def settle(bodies):
    resting = 0
    for _ in range(MAX_STEPS):
        p.stepSimulation()
        still = all(math.dist((0, 0, 0), p.getBaseVelocity(b)[0]) < 0.01 and math.dist((0, 0, 0), p.getBaseVelocity(b)[1]) < 0.1 for b in bodies)
        resting = resting + 1 if still else 0
        if resting >= HOLD:
            return True
    return False


def world(job):
    p.resetSimulation()
    p.setGravity(0, 0, -9.81)
    p.setTimeStep(DT)
    sx, sy = job["table_size_m"]
    table = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, 0.02])
    t = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=table, basePosition=[0, 0, -0.02])
    p.changeDynamics(t, -1, lateralFriction=FRICTION)


def run(job):
    # 1. The initial scene: drop and settle.
    world(job)
    bodies = {o["id"]: body(o["shape"], o["start"]) for o in job["objects"]}
    settle(list(bodies.values()))
    settled = {i: p.getBasePositionAndOrientation(b) for i, b in bodies.items()}
    # 2. Render depth and segmentation from the camera.
    cam = job["camera"]
    eye = cam["world_from_camera"]["translation_m"]
    q = cam["world_from_camera"]["rotation_xyzw"]
    fwd, up = rotate(q, [0, 0, 1]), rotate(q, [0, -1, 0])
    view = p.computeViewMatrix(eye, [eye[i] + fwd[i] for i in range(3)], up)
    fov_y = math.degrees(2 * math.atan(cam["height"] / 2 / cam["fy"]))
    proj = p.computeProjectionMatrixFOV(fov_y, cam["width"] / cam["height"], 0.01, 5.0)
    p.getCameraImage(cam["width"], cam["height"], view, proj, renderer=p.ER_TINY_RENDERER)
    # 3. The goal placement: others at their settled poses, the movable at its goal; settle check.
    world(job)
    placed = []
    for o in job["objects"]:
        if o["id"] == job["movable_id"]:
            pose = job["goal"]
        else:
            pos, orn = settled[o["id"]]
            pose = {"translation_m": list(pos), "rotation_xyzw": list(orn)}
        placed.append((o["id"], body(o["shape"], pose), pose["translation_m"]))
    at_rest = settle([b for _, b, _ in placed])
    moved = max(math.dist(p.getBasePositionAndOrientation(b)[0], start) for i, b, start in placed if i != job["movable_id"])
    return at_rest and moved < 0.01


def main(path):
    jobs = json.load(open(path))
    p.connect(p.DIRECT)
    start = time.perf_counter()
    realistic = sum(run(j) for j in jobs)
    seconds = time.perf_counter() - start
    print(json.dumps({"seconds": seconds, "instances": len(jobs), "realistic": realistic}))


if __name__ == "__main__":
    main(sys.argv[1])
