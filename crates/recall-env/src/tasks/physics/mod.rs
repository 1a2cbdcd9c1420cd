//! The rapier3d plumbing the simulated tasks share: a Z-up world with PyBullet's gravity,
//! fixed sub-stepping, robots as reduced-coordinate multibodies, direct joint torques,
//! joint state, and foot-ground contacts.
//!
//! Joints are multibody joints, as in PyBullet's Featherstone multibodies, so joint
//! coordinates are exact and limits are constraints rather than springs. rapier has no
//! joint-torque setter; [`Robot::step`] applies `+τ` about the joint axis to the child and
//! `−τ` to the parent before every sub-step, which maps to exactly the generalised force
//! `τ` on that joint and nothing on the others. Bodies never sleep, and the world is
//! rebuilt on every reset, so an episode depends on its seed and actions alone.
//!
//! A robot built without [`Robot::add_planar_root`] is free in 3D: rapier gives a
//! multibody whose root body is dynamic a free 6-DoF root joint.
//!
//! Joint limits follow Bullet's rule (rapier is patched for it, `vendor/README.md`): a
//! limit acts only on a joint that starts the sub-step at or past it, so a joint arriving
//! at speed overshoots within the step; it then goes no further, a small overshoot is
//! pushed back gently, and a deep one, as a reset may leave, is left until the joint
//! comes back.
//! Under full bang-bang torque PyBullet's Hopper, Walker2D and HalfCheetah reach 1.13,
//! 1.10 and 1.25 of their half-ranges (scaled positions, pybullet 3.2.7), ours 1.07, 1.08
//! and 1.23; HalfCheetah's back foot, driven into its lower limit from 0.05 rad inside,
//! is 0.0150, 0.0062 and 0.0025 rad past it after steps 1–3 in both
//! (`benches/physics_reference.rs`).
//!
//! Ground contacts follow Bullet's rules too: which points of a foot touch
//! ([`BulletManifolds`]), how hard a penetration is pushed out ([`CONTACT_ERP`]) and how
//! many iterations solve them ([`PGS_ITERATIONS`], each from zero impulses, after the
//! limits, so a contact pushing a joint into its limit can win); with rapier patched so that
//! friction on a planar robot's feet acts (`vendor/README.md`). A limp Hopper dropped on
//! its foot lands, bounces and settles on its heel as PyBullet's, to a few per cent.

mod ground_contact;

use rapier3d::parry::query::{DefaultQueryDispatcher, QueryDispatcher};
use rapier3d::prelude::nalgebra::Unit;
use rapier3d::prelude::*;

use ground_contact::{BulletManifolds, CapsulesOnGround, ContactPoint};

/// PyBullet's scenes use `gravity=9.8`, not MuJoCo's 9.81.
pub const GRAVITY: f32 = 9.8;

/// Bullet's damping of every multibody link, which PyBullet leaves at btMultiBody's
/// default of 0.04 for both its linear and angular coefficients: each link feels a force
/// `−m v (0.04 + 0.04 |v|)` and a torque `−I ω (0.04 + 0.04 |ω|)`. A pole spinning at
/// 5 rad/s in zero gravity loses 14% of its kinetic energy in 30 control steps to it.
pub const LINK_DAMPING: f32 = 0.04;

/// Collision group of robot geoms: they touch the ground only, as PyBullet's MJCF
/// models with `conaffinity="0"` (or chains whose only possible contacts are parents).
const ROBOT: Group = Group::GROUP_1;
const GROUND: Group = Group::GROUP_2;

/// PyBullet's stadium floor and the robot geoms both have lateral friction 0.8, and
/// Bullet multiplies the two.
const FRICTION: f32 = 0.8;

/// The share of a contact's penetration Bullet pushes out in one sub-step. Its
/// multibodies have no split impulse, so the push-out stays in the velocity: a limp
/// Hopper's toe, landing 3.4–7.7 mm deep from four drop heights, leaves the ground at
/// 0.90 of its depth per sub-step in PyBullet (pybullet 3.2.7), its heel, at the
/// surface, at 0. rapier's default (0.07 of it, with a stabilization pass that takes the
/// push-out back out of the velocity) made a landing foot stop dead where PyBullet's
/// bounces.
const CONTACT_ERP: f32 = 0.9;
/// PyBullet's tasks solve their constraints with 5 iterations (`numSolverIterations`).
/// With fewer, a walker's foot landing on one end overturns: the other end's push-out
/// drives the first end into the ground.
const PGS_ITERATIONS: usize = 5;

/// Bullet's collision margin around a link's geoms (m), which grows the box its inertia
/// and its contact reach are taken from.
const BULLET_MARGIN: f32 = 0.04;
/// Bullet's `gContactBreakingThreshold`: a link touches another within this share of
/// its "angular motion disc" (the radius of the sphere around its box, grown by the
/// margin, plus the box centre's distance from the centre of mass).
const BULLET_CONTACT_FACTOR: f32 = 0.02;

/// How a body's mass is spread, as PyBullet's MJCF importer spreads it (`getDynamicsInfo`),
/// which is not how the geometry spreads it: Bullet takes each link's moments of inertia
/// from the box around its geoms (grown by its 0.04 m collision margin around `fromto`
/// capsules), 1.2–2× the geoms' exact moments, and in files with local coordinates
/// (HalfCheetah's) it puts the centre of mass at the body's origin, its joint, rather
/// than at the geoms. The tasks take the moments PyBullet reports, so that their links
/// swing as PyBullet's do.
#[derive(Debug, Clone, Copy)]
pub struct Inertia {
    /// Principal moments about the body frame's x, y and z axes (kg·m²).
    pub moments: [f32; 3],
    /// The centre of mass in the body frame; `None` for the geoms' own centroid.
    pub centre: Option<[f32; 3]>,
}

impl Inertia {
    /// PyBullet's moments, with the mass at the geoms' centroid.
    pub const fn at_centroid(moments: [f32; 3]) -> Self {
        Self { moments, centre: None }
    }
}

/// What an actuator pushes: a hinge gets a torque, a slider a force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    Hinge,
    Slider,
}

/// An actuated (or observed) joint of a robot.
#[derive(Debug, Clone, Copy)]
pub struct Joint {
    handle: MultibodyJointHandle,
    parent: RigidBodyHandle,
    child: RigidBodyHandle,
    kind: JointKind,
    /// The joint axis in the parent's frame, to turn a scalar effort into a world vector.
    axis: Vector,
    /// `[lower, upper]` in radians or metres; `None` for a joint that turns freely.
    pub limits: Option<[f32; 2]>,
}

/// A simulated robot: the rapier world, the handles the task reads, and the stepping rule.
pub struct Robot {
    pub world: PhysicsWorld,
    /// Control step = `sub_steps` physics steps of `world.integration_parameters.dt`.
    sub_steps: usize,
    ground: Option<ColliderHandle>,
    /// The joints in PyBullet's order (the order of the MJCF file), which is the action order.
    pub joints: Vec<Joint>,
    /// Every dynamic body, for the link damping.
    links: Vec<Link>,
    /// Which of rapier's ground contacts the solver sees, and each collider's reach.
    contacts: BulletManifolds,
}

/// A dynamic body and what its damping needs.
#[derive(Debug, Clone, Copy)]
struct Link {
    body: RigidBodyHandle,
    mass: f32,
    /// Principal moments of inertia about the body frame's axes.
    moments: Vector,
    /// The pose at the start of the last sub-step: Bullet's cached link frame, which
    /// PyBullet reports (see [`Robot::reported_pose`]).
    cached_frame: Pose,
}

/// A capsule between two points given in the owning body's frame.
pub fn capsule(a: [f32; 3], b: [f32; 3], radius: f32) -> ColliderBuilder {
    ColliderBuilder::capsule_from_endpoints(Vector::from(a), Vector::from(b), radius)
}

impl Robot {
    /// An empty world stepping `sub_steps` times per control step of `control_dt` seconds.
    pub fn new(control_dt: f32, sub_steps: usize, solver_iterations: usize) -> Self {
        let mut world = PhysicsWorld { gravity: Vector::new(0.0, 0.0, -GRAVITY), ..PhysicsWorld::default() };
        world.integration_parameters.dt = control_dt / sub_steps as f32;
        world.integration_parameters.num_solver_iterations = solver_iterations;
        // Bullet's multibody solve: `PGS_ITERATIONS` iterations from zero impulses (no
        // warm start), and no stabilization pass, so what a limit or a contact pushes out
        // stays in the velocity.
        world.integration_parameters.num_internal_pgs_iterations = PGS_ITERATIONS;
        world.integration_parameters.warmstart_coefficient = 0.0;
        world.integration_parameters.num_internal_stabilization_iterations = 0;
        Self {
            world,
            sub_steps,
            ground: None,
            joints: Vec::new(),
            links: Vec::new(),
            contacts: BulletManifolds::default(),
        }
    }

    /// The plane `z = 0`, touched as in Bullet: through [`BulletManifolds`], with a
    /// push-out of [`CONTACT_ERP`]. Its manifolds with capsules are [`CapsulesOnGround`]'s.
    pub fn add_ground(&mut self) {
        let plane = ColliderBuilder::halfspace(Unit::new_unchecked(Vector::Z))
            .friction(FRICTION)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution(0.0)
            .collision_groups(InteractionGroups::new(GROUND, ROBOT, InteractionTestMode::And))
            .active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS);
        self.ground = Some(self.world.insert_collider(plane, None));
        self.world.narrow_phase.set_query_dispatcher(CapsulesOnGround.chain(DefaultQueryDispatcher));
        let parameters = &mut self.world.integration_parameters;
        // rapier's push-out per sub-step is ω h / (ω h + 2ζ): with ζ = 1 the constraint is
        // stiff (its softness, 0.3% of the impulse, is negligible) and ω h = 2ζ e / (1 − e).
        let damping_ratio = 1.0;
        let angular_frequency = 2.0 * damping_ratio * CONTACT_ERP / (1.0 - CONTACT_ERP) / parameters.dt;
        parameters.static_contact_softness =
            SpringCoefficients::new(angular_frequency / std::f32::consts::TAU, damping_ratio);
    }

    /// A fixed body at the origin, to hang a multibody from.
    pub fn add_anchor(&mut self) -> RigidBodyHandle {
        self.world.insert_body(RigidBodyBuilder::fixed())
    }

    /// A dynamic body with its frame at `origin` (world), made of `geoms` given in that frame.
    /// Its mass is the geoms' at `density`, as MuJoCo's `inertiafromgeom`; where the mass
    /// sits and how it turns are PyBullet's (see [`Inertia`]).
    pub fn add_body(
        &mut self,
        origin: [f32; 3],
        density: f32,
        geoms: &[ColliderBuilder],
        inertia: Inertia,
    ) -> BodyPart {
        let geometry: MassProperties =
            geoms.iter().map(|geom| geom.shape.mass_properties(density).transform_by(&geom.position)).sum();
        let centre = inertia.centre.map_or(geometry.local_com, Vector::from);
        let (mass, moments) = (geometry.mass(), Vector::from(inertia.moments));
        let mass_properties = MassProperties::new(centre, mass, moments);
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::from(origin))
                .additional_mass_properties(mass_properties)
                .can_sleep(false)
                .angular_damping(0.0),
        );
        let reach = Self::contact_reach(geoms, centre);
        let mut first = None;
        for geom in geoms {
            let geom = geom
                .clone()
                .density(0.0)
                .friction(FRICTION)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(InteractionGroups::new(ROBOT, GROUND, InteractionTestMode::And));
            let handle = self.world.insert_collider(geom, Some(body));
            self.contacts.reach.push((handle, reach));
            first.get_or_insert(handle);
        }
        let collider = first.expect("a body has at least one geom");
        // rapier would otherwise take in the additional mass only at the first step.
        let PhysicsWorld { bodies, colliders, .. } = &mut self.world;
        bodies[body].recompute_mass_properties_from_colliders(colliders);
        let cached_frame = *bodies[body].position();
        self.links.push(Link { body, mass, moments, cached_frame });
        BodyPart { body, collider }
    }

    /// How far from the ground Bullet counts a link made of `geoms` (centre of mass at
    /// `centre`, body frame) as touching it: its contact breaking threshold.
    fn contact_reach(geoms: &[ColliderBuilder], centre: Vector) -> f32 {
        let aabb = geoms
            .iter()
            .map(|geom| geom.shape.compute_aabb(&geom.position))
            .reduce(|a, b| a.merged(&b))
            .expect("a body has at least one geom");
        let disc = (aabb.half_extents() + Vector::splat(BULLET_MARGIN)).length() + (aabb.center() - centre).length();
        BULLET_CONTACT_FACTOR * disc
    }

    /// A joint from `parent` to `child` at `anchor` (world coordinates, bodies still at
    /// their build poses) about or along `axis`, limited to `limits` if given.
    pub fn add_joint(
        &mut self,
        kind: JointKind,
        parent: RigidBodyHandle,
        child: RigidBodyHandle,
        anchor: [f32; 3],
        axis: [f32; 3],
        limits: Option<[f32; 2]>,
    ) -> Joint {
        let anchor = Vector::from(anchor);
        let axis = Vector::from(axis).normalize();
        let local1 = anchor - self.world.bodies[parent].translation();
        let local2 = anchor - self.world.bodies[child].translation();
        let mut data: GenericJoint = match kind {
            JointKind::Hinge => RevoluteJointBuilder::new(axis)
                .local_anchor1(local1)
                .local_anchor2(local2)
                .contacts_enabled(false)
                .into(),
            JointKind::Slider => PrismaticJointBuilder::new(axis)
                .local_anchor1(local1)
                .local_anchor2(local2)
                .contacts_enabled(false)
                .into(),
        };
        if let Some(limits) = limits {
            let axis = match kind {
                JointKind::Hinge => JointAxis::AngX,
                JointKind::Slider => JointAxis::LinX,
            };
            data.set_limits(axis, limits);
        }
        let handle = self.world.multibody_joints.insert(parent, child, data, true).expect("a tree of joints");
        let joint = Joint { handle, parent, child, kind, axis, limits };
        self.joints.push(joint);
        joint
    }

    /// Frees `torso` in the x-z plane (slide x, slide z, hinge y about `pivot`, world
    /// coordinates) relative to a fixed anchor, like the `ignore*` root joints of
    /// PyBullet's planar walkers. In continuous time the pivot does not change the motion,
    /// but a step integrates the joint coordinates: a torso turning at ω about a pivot r
    /// away from its centre of mass drifts toward the pivot by about r ω² h² a sub-step.
    /// PyBullet's Hopper and Walker2D pivot at the origin, 1.25 m below the torso, and so
    /// drift; ours pivot where theirs do, so they drift alike.
    pub fn add_planar_root(&mut self, torso: RigidBodyHandle, pivot: [f32; 3]) {
        let anchor = self.add_anchor();
        let pivot = Vector::from(pivot);
        let root = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z)
            .local_anchor1(pivot)
            .local_anchor2(pivot - self.world.bodies[torso].translation())
            .contacts_enabled(false);
        self.world.multibody_joints.insert(anchor, torso, root, true).expect("the root joint");
    }

    /// Clears rapier's default joint damping, so only our torques and the contacts act.
    pub fn remove_joint_damping(&mut self) {
        let handle = self.multibody_joint();
        let (multibody, _) = self.world.multibody_joints.get_mut(handle).expect("joint in the world");
        multibody.damping_mut().fill(0.0);
    }

    /// Sets joint `i` to `position` with zero joint velocity (PyBullet's `resetJointState`)
    /// and moves the bodies accordingly.
    pub fn reset_joint(&mut self, i: usize, position: f32) {
        let joint = self.joints[i];
        let (current, _) = self.joint_state(i);
        let (multibody, link_id) = self.world.multibody_joints.get_mut(joint.handle).expect("joint in the world");
        let offset = multibody.link(link_id).expect("link of the joint").assembly_id();
        let mut displacement = vec![0.0; multibody.ndofs()];
        displacement[offset] = position - current;
        multibody.apply_displacements(&displacement);
        multibody.generalized_velocity_mut()[offset] = 0.0;
        // `true`: a free root (a robot without `add_planar_root`) takes its pose from its
        // body; rapier otherwise starts it at the origin.
        multibody.forward_kinematics(&self.world.bodies, true);
        multibody.update_rigid_bodies(&mut self.world.bodies, true);
        self.cache_link_frames();
    }

    /// `(position, velocity)` of joint `i`.
    pub fn joint_state(&self, i: usize) -> (f32, f32) {
        self.joints[i].state(&self.world.multibody_joints)
    }

    /// One control step: `efforts[i]` (N·m or N) held on joint `i` for every sub-step.
    /// Fails if the simulator produced a non-finite state.
    pub fn step(&mut self, efforts: &[f32]) -> Result<(), &'static str> {
        for sub_step in 0..self.sub_steps {
            if sub_step + 1 == self.sub_steps {
                self.cache_link_frames();
            }
            self.apply_efforts(efforts);
            self.world.step_with_events(&self.contacts, &());
            if !self.world.quarantine().is_empty() {
                return Err("body state");
            }
            self.refresh_link_velocities();
        }
        Ok(())
    }

    /// Where PyBullet reports `body` after a step. Bullet refreshes a link's cached frame
    /// before it integrates a sub-step, and `getLinkState` returns that frame unless asked
    /// to recompute it (`computeForwardKinematics`, which PyBullet's tasks leave off): so
    /// a link is reported where it was at the start of the last sub-step: HalfCheetah's
    /// torso, dropped, 0.67, 1.33 and 2.00 mm above where it is after steps 1–3, its
    /// downward speed times a sub-step, in pybullet 3.2.7 and here (`physics_reference`
    /// and `pybullet_reference.py` print both). The multibody's base, read with
    /// `getBasePositionAndOrientation`, is reported where it is.
    pub fn reported_pose(&self, body: RigidBodyHandle) -> Pose {
        let current = *self.body(body).position();
        let (multibody, _) = self.world.multibody_joints.get(self.multibody_joint()).expect("joint in the world");
        if multibody.root().rigid_body_handle() == body {
            return current;
        }
        self.links.iter().find(|link| link.body == body).map_or(current, |link| link.cached_frame)
    }

    /// Keeps every link's pose as its cached frame (see [`Robot::reported_pose`]).
    fn cache_link_frames(&mut self) {
        for link in &mut self.links {
            link.cached_frame = *self.world.bodies[link.body].position();
        }
    }

    /// A joint of the robot's one multibody, to reach the multibody by.
    fn multibody_joint(&self) -> MultibodyJointHandle {
        self.joints.first().expect("a robot with joints").handle
    }

    /// Gives the links' bodies the velocities the step ended with (rapier leaves them one
    /// velocity update behind), for the link damping and the observation.
    fn refresh_link_velocities(&mut self) {
        let handle = self.multibody_joint();
        let (multibody, _) = self.world.multibody_joints.get_mut(handle).expect("joint in the world");
        multibody.update_velocities(&mut self.world.bodies);
    }

    /// Sets every link's force and torque for the next physics step: its damping, then
    /// the joints' efforts.
    fn apply_efforts(&mut self, efforts: &[f32]) {
        let bodies = &mut self.world.bodies;
        for link in &self.links {
            let body = &mut bodies[link.body];
            let (v, w) = (body.linvel(), body.angvel());
            let rotation = *body.rotation();
            let spin = rotation * (link.moments * (rotation.inverse() * w));
            let force = -link.mass * LINK_DAMPING * (1.0 + v.length()) * v;
            body.reset_forces(false);
            body.reset_torques(false);
            body.add_force(force, false);
            body.add_torque(-LINK_DAMPING * (1.0 + w.length()) * spin, false);
        }
        for (joint, &effort) in self.joints.iter().zip(efforts) {
            let push = *bodies[joint.parent].rotation() * joint.axis * effort;
            match joint.kind {
                JointKind::Hinge => {
                    bodies[joint.child].add_torque(push, false);
                    bodies[joint.parent].add_torque(-push, false);
                }
                JointKind::Slider => {
                    bodies[joint.child].add_force(push, false);
                    bodies[joint.parent].add_force(-push, false);
                }
            }
        }
    }

    /// Whether `collider` touches the ground as PyBullet's `getContactPoints` says so: a
    /// point in Bullet's manifold, which holds points within the link's contact breaking
    /// threshold. That is 6.5 mm for Hopper's foot, where rapier's own contacts reach
    /// 20 mm (its prediction distance).
    pub fn touches_ground(&self, collider: ColliderHandle) -> bool {
        self.bullet_points(collider).next().is_some()
    }

    /// Where `collider` touches the ground (world coordinates) and the normal force (N)
    /// the last sub-step put there, for each point of Bullet's manifold, as PyBullet's
    /// `getContactPoints` lists them.
    pub fn ground_contacts(&self, collider: ColliderHandle) -> Vec<(Vector, f32)> {
        let position = self.world.colliders[collider].position();
        let dt = self.world.integration_parameters.dt;
        self.bullet_points(collider)
            .map(|(point, robot_first)| {
                let local = if robot_first { point.local_p1 } else { point.local_p2 };
                (position * local, point.data.impulse / dt)
            })
            .collect()
    }

    /// The points of the manifold between `collider` and the ground that Bullet's would
    /// hold, each with whether the robot's geom is the pair's first collider.
    fn bullet_points(&self, collider: ColliderHandle) -> impl Iterator<Item = (&ContactPoint, bool)> {
        let pair = self.ground.and_then(|ground| self.world.narrow_phase.contact_pair(collider, ground));
        pair.into_iter().flat_map(move |pair| {
            let robot_first = pair.collider1 == collider;
            pair.manifolds().iter().flat_map(move |manifold| {
                manifold
                    .points
                    .iter()
                    .filter(move |point| manifold.data.user_data & BulletManifolds::feature(point, robot_first) != 0)
                    .map(move |point| (point, robot_first))
            })
        })
    }

    /// Sets the torso's velocity along x, as a shove would.
    #[cfg(test)]
    pub fn shove(&mut self, speed: f32) {
        self.set_speed_of_freedom(self.torso_freedom(), speed);
    }

    /// The first degree of freedom of the link the first joint hangs from (the torso): x,
    /// for a free root and for a planar one. A planar walker's multibody is rooted at its
    /// fixed anchor, so that is not the multibody's first degree of freedom.
    #[cfg(test)]
    fn torso_freedom(&self) -> usize {
        let handle = self.multibody_joint();
        let (multibody, link_id) = self.world.multibody_joints.get(handle).expect("joint in the world");
        let torso = multibody.link(link_id).and_then(|link| link.parent_id()).expect("the first joint's parent");
        multibody.link(torso).expect("the torso's link").assembly_id()
    }

    /// Sets joint `i`'s velocity, leaving the others'.
    #[cfg(test)]
    pub fn spin_joint(&mut self, i: usize, speed: f32) {
        let (multibody, link_id) = self.world.multibody_joints.get(self.joints[i].handle).expect("joint in the world");
        let freedom = multibody.link(link_id).expect("link of the joint").assembly_id();
        self.set_speed_of_freedom(freedom, speed);
    }

    /// Moves a planar walker down by `depth`, at rest: along the planar root's z, the
    /// torso's second degree of freedom (after x).
    #[cfg(test)]
    pub fn lower_root(&mut self, depth: f32) {
        let z = self.torso_freedom() + 1;
        let handle = self.multibody_joint();
        let (multibody, _) = self.world.multibody_joints.get_mut(handle).expect("joint in the world");
        let mut displacement = vec![0.0; multibody.ndofs()];
        displacement[z] = -depth;
        multibody.apply_displacements(&displacement);
        multibody.forward_kinematics(&self.world.bodies, false);
        multibody.update_rigid_bodies(&mut self.world.bodies, true);
    }

    #[cfg(test)]
    fn set_speed_of_freedom(&mut self, freedom: usize, speed: f32) {
        let handle = self.multibody_joint();
        let (multibody, _) = self.world.multibody_joints.get_mut(handle).expect("joint in the world");
        multibody.generalized_velocity_mut()[freedom] = speed;
        multibody.forward_kinematics(&self.world.bodies, false);
        multibody.update_rigid_bodies(&mut self.world.bodies, true);
    }

    /// Kinetic plus potential energy of every dynamic body (for the conservation tests and
    /// the `physics_reference` bench).
    pub fn mechanical_energy(&self) -> f64 {
        let potential: f64 =
            self.dynamic_bodies().map(|body| f64::from(body.mass() * GRAVITY * body.center_of_mass().z)).sum();
        self.kinetic_energy() + potential
    }

    /// The largest change of [`Robot::mechanical_energy`] over `steps` control steps with
    /// no effort (for the conservation tests and the `physics_reference` bench).
    pub fn largest_energy_change(&mut self, steps: usize) -> f64 {
        let (start, idle) = (self.mechanical_energy(), vec![0.0; self.joints.len()]);
        let mut largest: f64 = 0.0;
        for _ in 0..steps {
            self.step(&idle).expect("a passive robot stays finite");
            largest = largest.max((self.mechanical_energy() - start).abs());
        }
        largest
    }

    /// Kinetic energy of every dynamic body.
    pub fn kinetic_energy(&self) -> f64 {
        self.dynamic_bodies()
            .map(|body| {
                let (v, w) = (body.linvel(), body.angvel());
                let local_w = body.rotation().inverse() * w;
                let inertia = body.mass_properties().local_mprops.reconstruct_inertia_matrix();
                f64::from(0.5 * body.mass() * v.length_squared() + 0.5 * local_w.dot(inertia * local_w))
            })
            .sum()
    }

    fn dynamic_bodies(&self) -> impl Iterator<Item = &RigidBody> {
        self.world.bodies.iter().map(|(_, body)| body).filter(|body| body.is_dynamic())
    }

    pub fn body(&self, handle: RigidBodyHandle) -> &RigidBody {
        &self.world.bodies[handle]
    }
}

impl Joint {
    /// `(position, velocity)` of the joint.
    fn state(&self, multibody_joints: &MultibodyJointSet) -> (f32, f32) {
        let (multibody, link_id) = multibody_joints.get(self.handle).expect("joint in the world");
        let link = multibody.link(link_id).expect("link of the joint");
        let coordinate = match self.kind {
            JointKind::Slider => 0,
            JointKind::Hinge => 3,
        };
        (link.joint().coords()[coordinate], multibody.joint_velocity(link)[0])
    }
}

/// A body and its first geom (the one whose ground contact a task may watch).
#[derive(Debug, Clone, Copy)]
pub struct BodyPart {
    pub body: RigidBodyHandle,
    pub collider: ColliderHandle,
}

/// Roll, pitch and yaw of a rotation, as Bullet's `getEulerFromQuaternion` (the
/// rotation is `Rz(yaw) · Ry(pitch) · Rx(roll)`).
pub fn roll_pitch_yaw(q: &Rotation) -> [f32; 3] {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lone hinged rod driven by a constant torque gains `τ·t/I` of angular speed, with
    /// `I` the given moment plus the geometry's mass at the given centre (parallel axes),
    /// less what the link damping takes (about 0.4% here).
    #[test]
    fn a_joint_torque_accelerates_by_torque_over_the_given_inertia() {
        let mut robot = Robot::new(0.01, 4, 4);
        robot.world.gravity = Vector::ZERO;
        let anchor = robot.add_anchor();
        let inertia = Inertia { moments: [0.05, 0.03, 0.01], centre: Some([0.0, 0.0, 0.1]) };
        let rod = robot.add_body([0.0; 3], 1000.0, &[capsule([0.0; 3], [0.0, 0.0, 0.5], 0.05)], inertia);
        robot.add_joint(JointKind::Hinge, anchor, rod.body, [0.0; 3], [0.0, 1.0, 0.0], None);
        robot.remove_joint_damping();
        let mass = 1000.0 * std::f32::consts::PI * 0.05f32.powi(2) * (0.5 + 4.0 / 3.0 * 0.05);
        assert!(
            (robot.body(rod.body).mass() - mass).abs() < 1e-4 * mass,
            "mass {} against the geometry's {mass}",
            robot.body(rod.body).mass()
        );
        for _ in 0..10 {
            robot.step(&[2.0]).unwrap();
        }
        let (_, speed) = robot.joint_state(0);
        let expected = 2.0 * 0.1 / (0.03 + mass * 0.1 * 0.1);
        assert!((speed - expected).abs() < 1e-2 * expected, "speed {speed}, expected {expected}");
        assert!(speed < expected, "the link damping slows it");
    }

    #[test]
    fn euler_angles_match_bullets_convention() {
        let q = Rotation::from_euler(glamx::EulerRot::ZYX, 0.3, -0.2, 0.1);
        let [r, p, y] = roll_pitch_yaw(&q);
        assert!((r - 0.1).abs() < 1e-5 && (p + 0.2).abs() < 1e-5 && (y - 0.3).abs() < 1e-5);
    }
}
