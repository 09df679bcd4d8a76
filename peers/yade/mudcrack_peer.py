# -*- coding: utf-8 -*-
"""mudcrack's model in YADE (Debian's 2023.02a): the reference that the engine is checked
against (docs/VERIFICATION.md). It reads what mudcrack exports and writes what mudcrack
imports, so both codes start from the same particles and bonds and are measured by the
same crack analysis.

    unshare -n yade -j1 -n -x peers/yade/mudcrack_peer.py MODE INPUT OUT

MODE
  trace    INPUT is an exact case (`mudcrack verify cases`): a start state and a protocol
           with a fixed time step. Every step: the drying laws, PFC's local damping and
           gravity done here in Python, exactly as mudcrack does them. Writes
           OUT_particles.csv and OUT_links.csv, the columns of `mudcrack verify trace`.
  dry      INPUT is a desiccation start state (`mudcrack export`). Dries it from w0 to wf
           with the laws, masses and time step refreshed every --every steps, YADE's own
           damping and gravity. Writes OUT/breaks.csv, OUT/end.csv and OUT/run.json, which
           `mudcrack import-peer` reads. Saves a checkpoint every --checkpoint-every steps;
           --resume goes on from the last one (run_dry).
  tensile  INPUT is a tensile-test start state. Pulls the grips apart as mudcrack does and
           writes OUT/curve.csv and OUT/run.json (`mudcrack verify tensile` reads them).

The model (the start state's `model.equations` lists it):
- disks in the plane z = 0 (blockedDOFs 'zXY'), masses and inertias of disks of thickness
  t set by hand: m = rho pi R^2 t, I = m R^2 / 2 (YADE would give spheres' masses);
- kn = ks = 2 min(R1, R2) t Ec / (R1 + R2), set on every interaction at every refresh
  (YADE's Ip2 gives 2 E R1 R2 / (R1 + R2): new contacts carry it until the next refresh);
- the contact bond: CohFrictPhys with fragile=True, normalAdhesion = shearAdhesion = Tn
  (a force: in 2023.02a adhesion is normalCohesion * min(R)^2, with no pi, so it is set
  directly), times d at the base, cohesionDisablesFriction=True (a bonded contact fails in
  shear at Ts alone, as PFC's contact bond), no moment (momentRotationLaw=False);
- a bond's reference gap is YADE's plastic normal displacement: unp = -gap_ref gives
  Fn = kn (pen - unp) = kn (gap_ref - gap), mudcrack's Fn in tension;
- after a break: Coulomb friction mu (CohFrictPhys.tangensOfFrictionAngle); YADE erases a
  bond broken in tension and makes a fresh contact if the pair touches again.

Where YADE differs from mudcrack by construction (VERIFICATION.md measures each):
- YADE's contact point lies in the middle of the overlap, so a shear force's lever is
  R - pen/2, where mudcrack's is R;
- `dry` and `tensile` use YADE's own damping (NewtonIntegrator.cundallDamp2nd: the sign of
  v + a dt/2, where PFC and mudcrack take v at the half step) and refresh the laws every
  --every steps instead of every step;
- `dry` labels a break with the mode YADE broke it in: the bonds loaded to WATCH_LOAD of their
  strength at a refresh are checked at every step of the next period (run.json counts the
  breaks of bonds that were not, `breaks_unwatched`, labelled at the refresh). The time and
  w written for a break are still those of the refresh that finds it.

KINEMATICS. Two definitions differ by a factor of order gap / R, and `trace
--mudcrack-kinematics` corrects both in Python to show that nothing else differs:
- the shear increment: YADE (ScGeom::getIncidentVel with avoidGranularRatcheting) scales the
  relative translational velocity by alpha = (R1 + R2) / d, d the distance of the centres, so
  that a pair turning as a rigid body shears nothing; mudcrack takes the velocities as they
  are, with spin levers R1, R2. The correction adds -ks (1 - alpha) ((v2 - v1) . t) dt along
  t to the stored shear force before each step;
- the shear force's lever: YADE applies the force at the middle of the overlap (lever
  R - pen/2); mudcrack at the surface (lever R). The correction replaces each free
  particle's torque by mudcrack's, -R Fs summed over its contacts, before the damping;
- (not of order gap / R) YADE turns the shear force with the contact to first order
  (ScGeom::rotate), mudcrack exactly: the correction inverts YADE's rotation.

YADE's launcher opens a telnet prompt (port 9000) and an XML-RPC server (port 21000):
run it in a private network namespace (`unshare -n`). `O.run(0)` never returns, so no
run here is asked for zero steps.
"""
import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree
from yade import utils  # noqa: F401  (O, engines, Vector3 are builtins of the launcher)

ap = argparse.ArgumentParser(prog='mudcrack_peer.py')
ap.add_argument('mode', choices=['trace', 'dry', 'tensile'])
ap.add_argument('input')
ap.add_argument('out')
ap.add_argument('--every', type=int, default=100,
                help='dry, tensile: refresh the laws, masses and time step every N steps')
ap.add_argument('--max-wall', type=float, default=1e9, help='stop after this many wall seconds')
ap.add_argument('--max-steps', type=int, default=None,
                help='dry: stop after this many steps of this invocation (the run is then incomplete)')
ap.add_argument('--checkpoint-every', type=int, default=20000,
                help='dry: save the run every N steps (0: never) to OUT/checkpoint.json and a '
                     'YADE scene beside it; --resume continues from the last one')
ap.add_argument('--resume', action='store_true',
                help='dry: continue from OUT/checkpoint.json where there is one (else start)')
ap.add_argument('--w-end', type=float, default=None,
                help='dry: stop at this mean water content, %% (the run is then incomplete)')
ap.add_argument('--mudcrack-kinematics', action='store_true',
                help="trace: correct YADE's shear increment and shear lever to mudcrack's "
                     "(see KINEMATICS below), so that the rest of the model is compared alone")
args = ap.parse_args(sys.argv[1:])

CODE = 'YADE ' + getattr(getattr(__import__('yade'), 'config', None), 'version', '?')

with open(args.input) as f:
    doc = json.load(f)
if args.mode == 'trace':
    START, PROTOCOL = doc['start'], doc['protocol']
else:
    START, PROTOCOL = doc, None
if START.get('format') != 'mudcrack-start-state' or START.get('format_version') != 1:
    sys.exit('%s: not a mudcrack start state of format version 1' % args.input)
MODEL = START['model']
if START['walls'] or START['wall_bonds']:
    sys.exit('%s: walls (a flat base or side walls) are not modelled here' % args.input)

T = MODEL['thickness_m']
W0, WF = MODEL['w_initial_pct'], MODEL['w_final_pct']
RATE = MODEL['drying_rate_pct_per_s']
ALPHA = MODEL['alpha']
GS, RHO_W = MODEL['specific_gravity'], MODEL['water_density_kg_m3']
D_BASE = MODEL['base_bond_factor']
MU_SOIL, MU_BASE = MODEL['friction_soil'], MODEL['friction_base']
DAMPING = MODEL['damping']
GRAVITY = MODEL['gravity_m_s2'] if START['scene']['kind'] == 'desiccation' else 0.0
MASS_SCALING = MODEL['mass_scaling']
if MODEL['evaporation_gradient'] > 0:
    sys.exit('%s: an evaporation gradient is not modelled here' % args.input)
if MASS_SCALING != 1.0:
    sys.exit('%s: mass scaling is not modelled here' % args.input)


def law(p, w):
    return p['offset'] + p['scale'] * math.exp(-p['rate'] * w)


def tn(w):
    return law(MODEL['tn_n'], w)


def ec(w):
    return law(MODEL['ec_mpa'], w) * 1e6


def radius_factor(w):
    # At w0 the factor is 1 (also for a tensile test, whose w0 may equal wf).
    return 1.0 if w == W0 else math.exp(-ALPHA * (W0 - w) / (W0 - WF))


def density(w):
    x = w / 100.0
    return (1.0 + x) / (1.0 / (GS * RHO_W) + x / RHO_W)


def w_at(t):
    return max(W0 - RATE * t, WF)


PARTS = START['particles']
SOIL = [p['id'] for p in PARTS if p['role'] == 'soil']
IS_BASE = [p['role'] == 'base' for p in PARTS]
R0 = [p['r0'] for p in PARTS]
N_FREE = len(SOIL)


def kn_of(r1, r2, e):
    return 2.0 * min(r1, r2) * T * e / (r1 + r2)


def set_disk_mass(b, r, rho):
    m = rho * math.pi * r * r * T
    b.state.mass = m
    i = 0.5 * m * r * r
    b.state.inertia = Vector3(i, i, i)


def pair(I):
    return (I.id1, I.id2) if I.id1 < I.id2 else (I.id2, I.id1)


def is_bonded(I):
    return I.isReal and not I.phys.cohesionBroken


# ------------------------------------------------------------------ the scene
O.reset()
W = W0
# One material for the soil, one for the base: CohFrictPhys takes tan(min(phi1, phi2)), so a
# fresh soil-base contact has the right friction when mu_base <= mu_soil (it is set on every
# interaction at each refresh anyway). young = Ec / R_mean gives fresh contacts about the
# right kn until the next refresh.
R_MEAN = START['packing']['mean_radius_m']
soil_mat = O.materials.append(CohFrictMat(young=ec(W) / R_MEAN, poisson=1.0, density=1000.0,
                                          frictionAngle=math.atan(MU_SOIL), isCohesive=True,
                                          fragile=True, momentRotationLaw=False,
                                          normalCohesion=0.0, shearCohesion=0.0))
base_mat = O.materials.append(CohFrictMat(young=ec(W) / R_MEAN, poisson=1.0, density=1000.0,
                                          frictionAngle=math.atan(MU_BASE), isCohesive=True,
                                          fragile=True, momentRotationLaw=False,
                                          normalCohesion=0.0, shearCohesion=0.0))
rho0 = density(W)
for p in PARTS:
    free = p['role'] == 'soil'
    b = utils.sphere((p['x'], p['y'], 0.0), p['radius'],
                     material=soil_mat if not IS_BASE[p['id']] else base_mat, fixed=not free)
    if free:
        b.state.blockedDOFs = 'zXY'
    set_disk_mass(b, p['radius'], rho0)
    k = O.bodies.append(b)
    assert k == p['id'], 'body ids follow the start state'
    O.bodies[k].state.vel = Vector3(p['vx'], p['vy'], 0.0)
    O.bodies[k].state.angVel = Vector3(0.0, 0.0, p['omega'])

law2 = Law2_ScGeom6D_CohFrictPhys_CohesionMoment()
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()]),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D()], [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys()], [law2]),
    NewtonIntegrator(damping=DAMPING, gravity=(0.0, -GRAVITY, 0.0)),
]


def set_link(I, w, bonded, gap_ref=0.0):
    r1, r2 = O.bodies[I.id1].shape.radius, O.bodies[I.id2].shape.radius
    ph = I.phys
    ph.kn = ph.ks = kn_of(r1, r2, ec(w))
    base = IS_BASE[I.id1] or IS_BASE[I.id2]
    ph.tangensOfFrictionAngle = MU_BASE if base else MU_SOIL
    ph.momentRotationLaw = False
    ph.fragile = True
    if bonded:
        s = tn(w) * (D_BASE if base else 1.0)
        ph.cohesionBroken = False
        ph.normalAdhesion = ph.shearAdhesion = s
        ph.cohesionDisablesFriction = True
        ph.unp = -gap_ref


O.dt = 1e-12
for bnd in START['bonds']:
    set_link(utils.createInteraction(bnd['i'], bnd['j']), W, True, bnd['gap_ref'])
for c in START['contacts']:
    set_link(utils.createInteraction(c['i'], c['j']), W, False)
BONDS0 = set((b['i'], b['j']) for b in START['bonds'])


def refresh(w, rho):
    """The laws at w: soil radii and masses, kn and ks of every interaction, the strength
    of every intact bond, and the friction of every interaction."""
    f = radius_factor(w)
    for k in SOIL:
        b = O.bodies[k]
        r = R0[k] * f
        b.shape.radius = r
        set_disk_mass(b, r, rho)
    e, s = ec(w), tn(w)
    for m in (soil_mat, base_mat):
        O.materials[m].young = e / (R_MEAN * f)
    for I in O.interactions:
        if not I.isReal:
            continue
        r1, r2 = O.bodies[I.id1].shape.radius, O.bodies[I.id2].shape.radius
        ph = I.phys
        ph.kn = ph.ks = kn_of(r1, r2, e)
        base = IS_BASE[I.id1] or IS_BASE[I.id2]
        ph.tangensOfFrictionAngle = MU_BASE if base else MU_SOIL
        if ph.cohesionBroken:
            # A broken bond is a plain contact: its force starts at contact, as mudcrack's.
            ph.unp = 0.0
        else:
            ph.normalAdhesion = ph.shearAdhesion = s * (D_BASE if base else 1.0)


def critical_dt(w):
    """mudcrack's rule: dt_safety min over free particles of sqrt(m/K) and sqrt(I/(K R^2)),
    K = the sum of kn over the pairs within R1 + R2 + skin and over every bond ever made
    (mudcrack never drops a bond from its neighbour list), at least Ec."""
    e = ec(w)
    n = len(PARTS)
    pos = np.array([[O.bodies[k].state.pos[0], O.bodies[k].state.pos[1]] for k in range(n)])
    rad = np.array([O.bodies[k].shape.radius for k in range(n)])
    skin = MODEL['skin_m']
    pairs = cKDTree(pos).query_pairs(2.0 * rad.max() + skin, output_type='ndarray')
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.hypot(*(pos[i] - pos[j]).T) < rad[i] + rad[j] + skin
    listed = set(map(tuple, np.sort(pairs[near], axis=1).tolist())) | BONDS0
    if listed:
        lp = np.array(sorted(listed))
        i, j = lp[:, 0], lp[:, 1]
        kn = 2.0 * np.minimum(rad[i], rad[j]) * T * e / (rad[i] + rad[j])
        ktot = np.bincount(i, kn, n) + np.bincount(j, kn, n)
    else:
        ktot = np.zeros(n)
    ktot = np.maximum(ktot[:N_FREE], e)
    mass = np.array([O.bodies[k].state.mass for k in range(N_FREE)])
    r = rad[:N_FREE]
    inertia = 0.5 * mass * r * r
    return MODEL['dt_safety'] * math.sqrt(min(np.min(mass / ktot), np.min(inertia / (ktot * r * r))))


def write_csv(path, header, rows):
    with open(path, 'w', newline='') as f:
        out = csv.writer(f)
        out.writerow(header)
        out.writerows(rows)


def floats(*xs):
    return [repr(float(x)) for x in xs]


# ------------------------------------------------------------------ trace: exact cases
def mudcrack_torques():
    """Replaces YADE's torque on every free particle by mudcrack's, -R Fs summed over its
    contacts: YADE applies the shear force at the middle of the overlap (lever R - pen/2)
    and adds the normal force's cross product with its lever, zero but for round-off. That
    round-off matters: local damping takes sign(omega), and a spin that is exactly 0 in one
    code (no shear yet) and 1e-17 rad/s in the other is damped in one only."""
    torque = [0.0] * N_FREE
    for I in O.interactions:
        if not I.isReal:
            continue
        n = I.geom.normal
        sf = I.phys.shearForce
        fs = -sf[0] * n[1] + sf[1] * n[0]
        for k in (I.id1, I.id2):
            if k < N_FREE:
                torque[k] += -O.bodies[k].shape.radius * fs
    for k in range(N_FREE):
        O.forces.addT(k, Vector3(0.0, 0.0, torque[k] - O.forces.t(k, True)[2]))


def pfc_damping():
    """PFC's local damping on the total force, weight included, with the velocity of the
    half step: F_k - damping |F_k| sign(v_k), and the same for the moment. NewtonIntegrator
    then runs without damping or gravity."""
    if args.mudcrack_kinematics:
        mudcrack_torques()
    for k in SOIL:
        b = O.bodies[k]
        f = O.forces.f(k, True)
        t = O.forces.t(k, True)
        fx, fy = f[0], f[1] - b.state.mass * GRAVITY
        v, om = b.state.vel, b.state.angVel[2]

        def damp(x, vel):
            return x if vel == 0.0 else x - math.copysign(DAMPING * abs(x), vel)
        O.forces.addF(k, Vector3(damp(fx, v[0]) - f[0], damp(fy, v[1]) - f[1], 0.0))
        O.forces.addT(k, Vector3(0.0, 0.0, damp(t[2], om) - t[2]))


def before_step():
    step = O.iter
    for mv in PROTOCOL.get('moves', []):
        if mv['at_step'] == step:
            O.bodies[mv['particle']].state.vel = Vector3(mv['vx'], mv['vy'], 0.0)
    # Every step, also without drying: a contact YADE made in the last step gets mudcrack's
    # kn before its second step.
    w = w_at(O.time) if PROTOCOL['drying'] else W0
    refresh(w, density(w))
    if args.mudcrack_kinematics:
        dt = O.dt
        for I in O.interactions:
            if not I.isReal:
                continue
            b1, b2 = O.bodies[I.id1], O.bodies[I.id2]
            d = b2.state.pos - b1.state.pos
            dist = d.norm()
            n = d / dist  # the normal this step's Ig2 computes
            t = Vector3(-n[1], n[0], 0.0)
            n_old = I.geom.normal
            fs_old = -I.phys.shearForce[0] * n_old[1] + I.phys.shearForce[1] * n_old[0]
            alpha = (b1.shape.radius + b2.shape.radius) / dist
            dv = (b2.state.vel - b1.state.vel).dot(t)
            # After this step's rotation the shear force must be mudcrack's: the old one
            # turned exactly to the new tangent, plus what YADE's alpha leaves out of the
            # increment. ScGeom::rotate maps X to X - X x (n_old x n_new) = [[1, -a], [a, 1]] X
            # with a = (n_old x n_new).z (a first-order rotation): its inverse is applied.
            want = t * (fs_old - I.phys.ks * (1.0 - alpha) * dv * dt)
            a = n_old[0] * n[1] - n_old[1] * n[0]
            I.phys.shearForce = Vector3(want[0] + a * want[1], want[1] - a * want[0], 0.0) / (1.0 + a * a)


TRACE_P, TRACE_L = [], []


def after_step():
    step = O.iter + 1  # O.iter counts the step being taken until all engines have run
    if step % PROTOCOL['record_every'] != 0:
        return
    for k in SOIL:
        s = O.bodies[k].state
        TRACE_P.append([step, k] + floats(s.pos[0], s.pos[1], s.vel[0], s.vel[1], s.angVel[2]))
    for I in O.interactions:
        if not I.isReal:
            continue
        i, j = pair(I)
        if i >= N_FREE and (i, j) not in BONDS0:
            continue  # two kinematic particles: mudcrack lists no such contact
        # YADE's normal points from id1 to id2 and its forces are those on id2, with Fn > 0
        # in compression. mudcrack's fn (tension > 0) and its shear force on j along
        # t = perp(n), n from i to j, read the same whichever of the pair is id1.
        n = I.geom.normal
        fn = -I.phys.normalForce.dot(n)
        sf = I.phys.shearForce
        fs = -sf[0] * n[1] + sf[1] * n[0]
        if is_bonded(I):
            state = 'bonded'
        elif (i, j) in BONDS0:
            state = 'broken'
        elif fn != 0.0:
            state = 'contact'
        else:
            continue
        TRACE_L.append([step, i, j] + floats(fn, fs) + [state])


def run_trace():
    O.engines = O.engines[:3] + [
        PyRunner(command='pfc_damping()', iterPeriod=1, initRun=True),
        NewtonIntegrator(damping=0.0, gravity=(0.0, 0.0, 0.0)),
        PyRunner(command='after_step()', iterPeriod=1, initRun=True),
    ]
    O.engines = [O.engines[0], PyRunner(command='before_step()', iterPeriod=1, initRun=True)] + O.engines[1:]
    O.dt = PROTOCOL['dt_s']
    if PROTOCOL['steps'] > 0:
        O.run(PROTOCOL['steps'], True)
    write_csv(args.out + '_particles.csv', ['step', 'id', 'x', 'y', 'vx', 'vy', 'omega'], TRACE_P)
    write_csv(args.out + '_links.csv', ['step', 'i', 'j', 'fn_n', 'fs_n', 'state'], TRACE_L)


# ------------------------------------------------------------------ dry: the drying
def contact_point(i, j):
    a, b = O.bodies[i], O.bodies[j]
    pa, pb = a.state.pos, b.state.pos
    d = pb - pa
    dist = d.norm()
    gap = dist - a.shape.radius - b.shape.radius
    s = (a.shape.radius + 0.5 * gap) / dist
    return pa[0] + s * d[0], pa[1] + s * d[1]


def real_interaction(i, j):
    try:
        return O.interactions[i, j].isReal
    except IndexError:
        return False


# A bond whose load is at least this share of its strength at a refresh is watched at every
# step of the next period, so that its break is seen when it happens. The mode can only be
# read then: YADE erases a bond broken in tension at once, and one broken in shear while its
# pair is in tension on the next step (normalAdhesion is 0 after SetBreakingState), so at the
# next refresh both are simply gone. Labelled there, every shear break in tension would be
# called a tension break (it was, before this watch: VERIFICATION.md part c).
WATCH_LOAD = 0.5


def load_share(I):
    """The larger of tension / Tn and |Fs| / Ts of a bonded interaction, at its last step."""
    ph = I.phys
    if ph.normalAdhesion <= 0.0:
        return 1.0
    tension = -ph.kn * (I.geom.penetrationDepth - ph.unp)
    return max(tension / ph.normalAdhesion, ph.shearForce.norm() / ph.shearAdhesion)


def broke_how(p):
    """'tension' if bond p is gone, 'shear' if it is a contact whose cohesion broke, None if
    it is still bonded."""
    try:
        I = O.interactions[p[0], p[1]]
    except IndexError:
        return 'tension'
    if not I.isReal:
        return 'tension'
    return 'shear' if I.phys.cohesionBroken else None


def run_watched(steps, watched, seen):
    """Runs `steps` steps, one at a time while any bond is watched, and puts in `seen` the
    mode of each watched bond that breaks. Returns the seconds spent checking, in Python."""
    if not watched:
        O.run(steps, True)
        return 0.0
    checking = 0.0
    for _ in range(steps):
        O.step()
        t0 = time.time()
        for p in list(watched):
            mode = broke_how(p)
            if mode is not None:
                seen[p] = mode
                watched.discard(p)
        checking += time.time() - t0
    return checking


CHECKPOINT = 'checkpoint.json'


def fsync_path(path):
    """Flushes a file (or a directory's entries) to the disk, so that a machine that stops
    hard keeps what a rename names."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomically(path, value, indent=None):
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(value, f, indent=indent)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_path(os.path.dirname(path) or '.')


def save_checkpoint(state):
    """Saves the run at a refresh: YADE's scene (bodies, interactions, engines, time step,
    time) with O.save, and the script's own state beside it in OUT/checkpoint.json. The
    scene file is new each time and checkpoint.json is replaced atomically, naming it; the
    older scene files go only after that, so a kill at any point leaves a consistent pair.

    The run then goes on from the scene it saved, loaded back: O.load rebuilds the collider,
    which finds new contacts in another order than one that has run all along, and so sums
    the forces in another order. Loaded back here too, a run that goes on and one resumed
    later are the same bits."""
    scene = 'checkpoint-%d.yade.gz' % O.iter
    O.save(os.path.join(args.out, scene))
    fsync_path(os.path.join(args.out, scene))
    O.load(os.path.join(args.out, scene))
    state = dict(state, scene=scene, iter=O.iter, time_s=O.time,
                 content_hash=START['content_hash'], refresh_every_steps=args.every,
                 checkpoint_every_steps=args.checkpoint_every, w_end=args.w_end)
    write_json_atomically(os.path.join(args.out, CHECKPOINT), state)
    remove_checkpoints(keep=scene)


def remove_checkpoints(keep=None):
    for name in os.listdir(args.out):
        if name.startswith('checkpoint-') and name.endswith('.yade.gz') and name != keep:
            os.remove(os.path.join(args.out, name))


def load_checkpoint():
    """The state saved by save_checkpoint, with YADE's scene loaded, or None if OUT has none.
    A checkpoint of another start state, refresh period, checkpoint period (where the
    checkpoints fall changes the bits) or --w-end is refused."""
    path = os.path.join(args.out, CHECKPOINT)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        state = json.load(f)
    # The first checkpoints (session 25) did not name their period: it was the default.
    state.setdefault('checkpoint_every_steps', ap.get_default('checkpoint_every'))
    for key, want in (('content_hash', START['content_hash']), ('refresh_every_steps', args.every),
                      ('checkpoint_every_steps', args.checkpoint_every), ('w_end', args.w_end)):
        if state.get(key) != want:
            sys.exit('%s: %s is %r, this run has %r: not this run\'s checkpoint'
                     % (path, key, state.get(key), want))
    scene = os.path.join(args.out, state['scene'])
    if not os.path.exists(scene):
        sys.exit('%s: its scene %s is missing' % (path, scene))
    O.load(scene)
    if O.iter != state['iter']:
        sys.exit('%s: names step %d, its scene is at step %d' % (path, state['iter'], O.iter))
    return state


def run_dry():
    """Dries the start state to the end of the schedule (or to --w-end). A run stopped by
    --max-wall or --max-steps (or killed) keeps its last checkpoint; a stopped one also writes
    its results so far, marked incomplete. With --resume the next run goes on from the last
    checkpoint, to the same bits as a run that did not stop (save_checkpoint;
    tests/verification.rs). Checkpoints change the bits of a run, not its model: one with
    --checkpoint-every 0 differs from one with."""
    os.makedirs(args.out, exist_ok=True)
    t_end = (W0 - (WF if args.w_end is None else max(args.w_end, WF))) / RATE
    t_schedule = (W0 - WF) / RATE
    state = load_checkpoint() if args.resume else None
    if state is None:
        state = {'bonded': sorted(BONDS0), 'breaks': [], 'seen': [], 'unwatched': 0, 'dts': [],
                 'wall_seconds': 0.0, 'python_seconds': 0.0, 'resumed': 0}
    else:
        state['resumed'] += 1
        print('DRY resumed at iter=%d t=%.4f' % (O.iter, O.time))
    bonded = set(tuple(p) for p in state['bonded'])
    breaks = state['breaks']
    seen = {(i, j): mode for (i, j, mode) in state['seen']}
    unwatched = state['unwatched']
    dts = state['dts']
    wall0 = time.time()
    python_s = state['python_seconds']
    iter0 = last_saved = O.iter

    def so_far():
        return {'bonded': sorted(bonded), 'breaks': breaks,
                'seen': [[i, j, m] for ((i, j), m) in sorted(seen.items())], 'unwatched': unwatched,
                'dts': dts, 'wall_seconds': state['wall_seconds'] + time.time() - wall0,
                'python_seconds': python_s, 'resumed': state['resumed']}

    while True:
        t0 = time.time()
        w = w_at(O.time)
        refresh(w, density(w))
        intact = [I for I in O.interactions if is_bonded(I)]
        now = set(pair(I) for I in intact)
        for (i, j) in sorted(bonded - now):
            # The mode seen at the step of the break (WATCH_LOAD). A bond not watched is
            # labelled here as before: a contact left means shear, none tension.
            mode = seen.pop((i, j), None)
            if mode is None:
                unwatched += 1
                mode = 'shear' if real_interaction(i, j) else 'tension'
            x, y = contact_point(i, j)
            breaks.append([repr(O.time), repr(w)] + floats(x, y) + [i, j, mode])
        bonded &= now
        watched = set(pair(I) for I in intact if load_share(I) >= WATCH_LOAD)
        # Here, after a refresh and its breaks, a checkpoint holds all the run needs: the
        # next refresh (after a resume) finds the same laws, bonds and watch list.
        if O.time >= t_end - 1e-12:
            break
        if args.checkpoint_every > 0 and O.iter - last_saved >= args.checkpoint_every:
            python_s += time.time() - t0
            t0 = time.time()
            save_checkpoint(so_far())
            last_saved = O.iter
        # A stop saves no checkpoint of its own (that would load the scene back at a step
        # where a run that goes on does not): a resume repeats the steps since the last one.
        if (time.time() - wall0 > args.max_wall
                or (args.max_steps is not None and O.iter - iter0 >= args.max_steps)):
            break
        O.dt = critical_dt(w)
        dts.append(O.dt)
        python_s += time.time() - t0
        # Up to the end of the schedule, never beyond it by more than a step; no further than
        # --max-steps.
        steps = max(1, min(args.every, int(math.ceil((t_end - O.time) / O.dt))))
        if args.max_steps is not None:
            steps = max(1, min(steps, iter0 + args.max_steps - O.iter))
        python_s += run_watched(steps, watched, seen)
        if O.iter % (args.every * 200) < steps:
            print('DRY w=%.3f t=%.4f iter=%d dt=%.3e bonds=%d broken=%d (unwatched %d) wall=%.0f s '
                  '(python %.0f s)' % (w, O.time, O.iter, O.dt, len(bonded), len(breaks), unwatched,
                                       state['wall_seconds'] + time.time() - wall0, python_s))
            sys.stdout.flush()
    complete = O.time >= t_schedule - 1e-12
    done = O.time >= t_end - 1e-12
    wall = state['wall_seconds'] + time.time() - wall0
    write_csv(os.path.join(args.out, 'breaks.csv'),
              ['time_s', 'w_pct', 'x_m', 'y_m', 'i', 'j', 'mode'], breaks)
    end = []
    for p in PARTS:
        s = O.bodies[p['id']]
        end.append([p['id']] + floats(s.state.pos[0], s.state.pos[1], s.shape.radius,
                                      s.state.vel[0], s.state.vel[1]))
    write_csv(os.path.join(args.out, 'end.csv'), ['id', 'x', 'y', 'radius', 'vx', 'vy'], end)
    # run.json last: it tells compare.sh the results are whole. 'stopped' marks a run cut by
    # --max-wall or --max-steps, which a resume continues (from its last checkpoint, or from
    # the start if it had none).
    write_json_atomically(os.path.join(args.out, 'run.json'), {
        'code': CODE, 'content_hash': START['content_hash'], 'w_end_pct': w_at(O.time),
        'time_s': O.time, 'steps': O.iter, 'dt_min_s': min(dts, default=O.dt),
        'dt_max_s': max(dts, default=O.dt),
        'wall_seconds': wall, 'python_seconds': python_s, 'refresh_every_steps': args.every,
        'watch_load': WATCH_LOAD, 'breaks_unwatched': unwatched,
        'resumed': state['resumed'], 'stopped': not done, 'complete': complete}, indent=1)
    if done:
        # Done (to the end, or to --w-end): nothing is left to resume. The checkpoint goes
        # before its scenes, so that none names a scene that is gone.
        if os.path.exists(os.path.join(args.out, CHECKPOINT)):
            os.remove(os.path.join(args.out, CHECKPOINT))
        remove_checkpoints()
    print('DRYRESULT steps=%d broken=%d wall=%.1f s' % (O.iter, len(breaks), wall))


# ------------------------------------------------------------------ tensile: the test of Fig. 5
TENSILE = {}


def tensile_step():
    """After each step: the curve's next point when the strain has grown by a strain step
    (the force on the right grip over the width), the stop rule, and before the next step
    the time step and the refresh when due. Pauses the run when the test is over."""
    g, st = MODEL['tensile'], TENSILE
    strain = g['speed_m_s'] * (O.time + O.dt) / g['gauge_m']  # O.time advances after the engines
    done = False
    if strain >= st['curve'][-1][0] + g['strain_step']:
        force = sum(O.forces.f(k, True)[0] for k in st['right'])
        stress = -force / (g['width_m'] * T) / 1e3
        st['curve'].append((strain, stress))
        if stress > st['peak']:
            st['peak'], st['strain_at_peak'] = stress, strain
        elif stress < g['stop_fraction_of_peak'] * st['peak'] and strain > st['strain_at_peak']:
            broken = len(BONDS0) - sum(1 for I in O.interactions if is_bonded(I))
            done = broken > 0
        done = done or strain >= g['max_strain']
    if done or time.time() - st['wall0'] > args.max_wall:
        O.pause()
        return
    step = O.iter + 1
    if step % args.every == 0:
        refresh(W0, density(W0))
    if step % MODEL['dt_every_steps'] == 0:
        O.dt = critical_dt(W0)
        st['dts'].append(O.dt)


def run_tensile():
    os.makedirs(args.out, exist_ok=True)
    g = MODEL['tensile']
    TENSILE.update(right=[k for k in range(g['right_grip_start'], len(PARTS)) if PARTS[k]['role'] == 'grip'],
                   curve=[(0.0, 0.0)], peak=0.0, strain_at_peak=0.0, wall0=time.time(), dts=[])
    refresh(W0, density(W0))
    O.dt = critical_dt(W0)
    TENSILE['dts'].append(O.dt)
    O.engines = O.engines + [PyRunner(command='tensile_step()', iterPeriod=1, initRun=True)]
    O.run(START['scene']['numerics']['max_steps'], True)
    st = TENSILE
    wall = time.time() - st['wall0']
    write_csv(os.path.join(args.out, 'curve.csv'), ['strain', 'stress_kpa'],
              [floats(e, s) for (e, s) in st['curve']])
    with open(os.path.join(args.out, 'run.json'), 'w') as f:
        json.dump({'code': CODE, 'content_hash': START['content_hash'], 'w_pct': W0,
                   'steps': O.iter, 'time_s': O.time, 'dt_min_s': min(st['dts']),
                   'dt_max_s': max(st['dts']), 'wall_seconds': wall, 'peak_kpa': st['peak'],
                   'strain_at_peak': st['strain_at_peak'], 'refresh_every_steps': args.every}, f, indent=1)
    print('TENSILERESULT peak=%.4f kPa steps=%d wall=%.1f s' % (st['peak'], O.iter, wall))


{'trace': run_trace, 'dry': run_dry, 'tensile': run_tensile}[args.mode]()
sys.exit(0)
