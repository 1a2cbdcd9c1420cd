//! How a robot's geoms touch the ground: which of rapier's contact points the solver sees
//! (Bullet's rule, [`BulletManifolds`]), and a capsule's manifold with the ground computed
//! in place ([`CapsulesOnGround`]).

use rapier3d::parry::query::details::{NormalConstraints, ShapeCastOptions};
use rapier3d::parry::query::{
    ClosestPoints, ContactManifoldsWorkspace, NonlinearRigidMotion, PersistentQueryDispatcher, QueryDispatcher,
    ShapeCastHit, ShapeDistance, ShapeIntersection, Unsupported,
};
use rapier3d::parry::shape::{HalfSpace, PackedFeatureId, PolygonalFeature, PolygonalFeatureMap, Shape, ShapeType};
use rapier3d::prelude::*;

/// A point of a contact manifold, as rapier keeps it.
pub(super) type ContactPoint = TrackedContact<ContactData>;

/// Bullet's persistent contact manifold between a robot's geom and the ground, as a
/// filter on rapier's. Bullet adds one point per step, the geom's deepest (a capsule's
/// lower end), keeps it while it stays within the link's contact breaking threshold,
/// and solves only the points it keeps; rapier puts a capsule's both ends in its
/// manifold as soon as they come within its 20 mm prediction distance. A capsule foot
/// landing flat on PyBullet touches with its lower end first, and from then on with
/// that end alone while the other stays lifted.
#[derive(Default)]
pub(super) struct BulletManifolds {
    /// Each robot collider's contact breaking threshold (m).
    pub(super) reach: Vec<(ColliderHandle, f32)>,
}

impl BulletManifolds {
    /// The bit of `point`'s feature on the robot's geom (a capsule's end, a ball's
    /// surface) in a manifold's user data.
    pub(super) fn feature(point: &ContactPoint, robot_first: bool) -> u32 {
        1 << ((if robot_first { point.fid1 } else { point.fid2 }).0 & 31)
    }

    pub(super) fn reach(&self, collider: ColliderHandle) -> Option<f32> {
        self.reach.iter().find_map(|&(handle, reach)| (handle == collider).then_some(reach))
    }
}

impl PhysicsHooks for BulletManifolds {
    /// Keeps the manifold's points (by their feature on the robot's geom, in the
    /// manifold's user data) from step to step, adds the deepest, and hands only those
    /// to the solver.
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let (robot_first, reach) = match (self.reach(context.collider1), self.reach(context.collider2)) {
            (Some(reach), _) => (true, reach),
            (None, Some(reach)) => (false, reach),
            (None, None) => return,
        };
        let Some(rigid) = context.rigid_mut() else { return };
        let points = &rigid.manifold.points;
        let feature = |point| Self::feature(point, robot_first);
        let within_reach =
            points.iter().filter(|point| point.dist <= reach).fold(0, |mask, point| mask | feature(point));
        let mut kept = *rigid.user_data & within_reach;
        if let Some(deepest) = points.iter().min_by(|a, b| a.dist.total_cmp(&b.dist))
            && deepest.dist <= reach
        {
            kept |= feature(deepest);
        }
        *rigid.user_data = kept;
        rigid.solver_contacts.retain(|contact| {
            let point = &points[(contact.contact_id[0] & !NEW_CONTACT_BIT) as usize];
            kept & feature(point) != 0
        });
    }
}

/// The contact manifold of a capsule and the ground, as parry's `contact_manifold_halfspace_pfm`
/// computes it, to the bit, but in place: parry moves the manifold's points out to match the
/// new ones against, so that every capsule near the ground allocated a new list of points at
/// every sub-step. Other queries fall through to the next dispatcher of the chain.
pub(super) struct CapsulesOnGround;

/// The most points a manifold of a feature with a plane holds (`PolygonalFeature`'s vertices).
const MAX_FEATURE_POINTS: usize = 4;

impl CapsulesOnGround {
    /// The ground's half-space, the capsule's feature map and radius, and whether the capsule
    /// is the pair's first shape; `None` for any other pair.
    fn split<'a>(
        g1: &'a dyn Shape,
        g2: &'a dyn Shape,
    ) -> Option<(&'a HalfSpace, (&'a dyn PolygonalFeatureMap, f32), bool)> {
        match (g1.shape_type(), g2.shape_type()) {
            (ShapeType::HalfSpace, ShapeType::Capsule) => {
                Some((g1.as_halfspace()?, g2.as_polygonal_feature_map()?, false))
            }
            (ShapeType::Capsule, ShapeType::HalfSpace) => {
                Some((g2.as_halfspace()?, g1.as_polygonal_feature_map()?, true))
            }
            _ => None,
        }
    }

    /// parry's `contact_manifold_halfspace_pfm`, with the old points copied to the stack.
    fn update_manifold(
        pos12: &Pose,
        halfspace1: &HalfSpace,
        (pfm2, border_radius2): (&dyn PolygonalFeatureMap, f32),
        prediction: f32,
        manifold: &mut ContactManifold,
        flipped: bool,
    ) {
        let normal1_2 = pos12.rotation.inverse() * halfspace1.normal;
        let mut feature2 = PolygonalFeature::default();
        pfm2.local_support_feature(-normal1_2, &mut feature2);
        let unknown = PackedFeatureId::UNKNOWN;
        let mut old_points = [ContactPoint::new(Vector::ZERO, Vector::ZERO, unknown, unknown, 0.0); MAX_FEATURE_POINTS];
        let old_points = &mut old_points[..manifold.points.len()];
        old_points.copy_from_slice(&manifold.points);
        manifold.points.clear();
        for i in 0..feature2.num_vertices {
            let vtx2 = feature2.vertices[i];
            let vtx2_1 = pos12 * vtx2;
            let dist_to_plane = vtx2_1.dot(halfspace1.normal);
            if dist_to_plane - border_radius2 <= prediction {
                manifold.points.push(ContactPoint::flipped(
                    vtx2_1 - halfspace1.normal * dist_to_plane,
                    vtx2 - normal1_2 * border_radius2,
                    PackedFeatureId::face(0),
                    feature2.vids[i],
                    dist_to_plane - border_radius2,
                    flipped,
                ));
            }
        }
        if flipped {
            manifold.local_n1 = -normal1_2;
            manifold.local_n2 = halfspace1.normal;
        } else {
            manifold.local_n1 = halfspace1.normal;
            manifold.local_n2 = -normal1_2;
        }
        manifold.match_contacts(old_points);
    }
}

impl PersistentQueryDispatcher<ContactManifoldData, ContactData> for CapsulesOnGround {
    fn contact_manifolds(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: f32,
        manifolds: &mut Vec<ContactManifold>,
        _: &mut Option<ContactManifoldsWorkspace>,
    ) -> Result<(), Unsupported> {
        if Self::split(g1, g2).is_none() {
            return Err(Unsupported);
        }
        if manifolds.is_empty() {
            manifolds.push(ContactManifold::new());
        }
        self.contact_manifold_convex_convex(pos12, g1, g2, None, None, prediction, &mut manifolds[0])
    }

    fn contact_manifold_convex_convex(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        _: Option<&dyn NormalConstraints>,
        _: Option<&dyn NormalConstraints>,
        prediction: f32,
        manifold: &mut ContactManifold,
    ) -> Result<(), Unsupported> {
        let Some((ground, capsule, capsule_first)) = Self::split(g1, g2) else { return Err(Unsupported) };
        if manifold.points.len() > MAX_FEATURE_POINTS {
            return Err(Unsupported);
        }
        // parry measures from the half-space.
        let pos12 = if capsule_first { pos12.inverse() } else { *pos12 };
        Self::update_manifold(&pos12, ground, capsule, prediction, manifold, capsule_first);
        Ok(())
    }
}

/// Only the contact manifolds above.
impl QueryDispatcher for CapsulesOnGround {
    fn intersection_test(&self, _: &Pose, _: &dyn Shape, _: &dyn Shape) -> Result<ShapeIntersection, Unsupported> {
        Err(Unsupported)
    }

    fn distance(&self, _: &Pose, _: &dyn Shape, _: &dyn Shape) -> Result<ShapeDistance, Unsupported> {
        Err(Unsupported)
    }

    fn contact(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: f32,
    ) -> Result<Option<rapier3d::parry::query::Contact>, Unsupported> {
        Err(Unsupported)
    }

    fn closest_points(&self, _: &Pose, _: &dyn Shape, _: &dyn Shape, _: f32) -> Result<ClosestPoints, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes(
        &self,
        _: &Pose,
        _: Vector,
        _: &dyn Shape,
        _: &dyn Shape,
        _: ShapeCastOptions,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes_nonlinear(
        &self,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: f32,
        _: f32,
        _: bool,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }
}
