//! One value for each of a trainer's loop processes: its driver, its
//! controller and its behaviour host.

use std::ops::{Index, IndexMut};
use tonus_roles::Role;

/// The roles of a trainer's loop, in the order they are stopped (the
/// driver first: its output goes off before the controller stops
/// commanding), which is also the order of [`PerRole::to_array`].
pub const ROLES: [Role; 3] = [Role::Driver, Role::Controller, Role::BehaviourHost];

/// A value per loop role, indexed by the role itself.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PerRole<T> {
    /// The driver's.
    pub driver: T,
    /// The controller's.
    pub controller: T,
    /// The behaviour host's.
    pub behaviour_host: T,
}

impl<T> PerRole<T> {
    /// Each role's value from `f`, called in [`ROLES`] order.
    pub fn from_fn(mut f: impl FnMut(Role) -> T) -> Self {
        Self {
            driver: f(Role::Driver),
            controller: f(Role::Controller),
            behaviour_host: f(Role::BehaviourHost),
        }
    }

    /// The roles and their values, in [`ROLES`] order.
    pub fn iter(&self) -> impl Iterator<Item = (Role, &T)> {
        [
            (Role::Driver, &self.driver),
            (Role::Controller, &self.controller),
            (Role::BehaviourHost, &self.behaviour_host),
        ]
        .into_iter()
    }

    /// The roles and their values, in [`ROLES`] order.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = (Role, &mut T)> {
        [
            (Role::Driver, &mut self.driver),
            (Role::Controller, &mut self.controller),
            (Role::BehaviourHost, &mut self.behaviour_host),
        ]
        .into_iter()
    }

    /// Each role's value through `f`.
    pub fn map<U>(&self, mut f: impl FnMut(&T) -> U) -> PerRole<U> {
        PerRole {
            driver: f(&self.driver),
            controller: f(&self.controller),
            behaviour_host: f(&self.behaviour_host),
        }
    }

    /// The values in [`ROLES`] order, the layout of the messages' per-role
    /// arrays (`TrainerStatus::pids`, `TrainerStatus::realtime`).
    pub fn to_array(self) -> [T; 3] {
        [self.driver, self.controller, self.behaviour_host]
    }
}

impl<T> Index<Role> for PerRole<T> {
    type Output = T;

    /// # Panics
    ///
    /// For a role that is not one of a trainer's loop (the supervisor, a
    /// recorder): every role the supervisor indexes with comes from
    /// [`ROLES`] (a `tonus restart` names its role from that list).
    fn index(&self, role: Role) -> &T {
        match role {
            Role::Driver => &self.driver,
            Role::Controller => &self.controller,
            Role::BehaviourHost => &self.behaviour_host,
            Role::Supervisor | Role::Recorder => {
                unreachable!("{role} is not a role of a trainer's loop")
            }
        }
    }
}

impl<T> IndexMut<Role> for PerRole<T> {
    fn index_mut(&mut self, role: Role) -> &mut T {
        match role {
            Role::Driver => &mut self.driver,
            Role::Controller => &mut self.controller,
            Role::BehaviourHost => &mut self.behaviour_host,
            Role::Supervisor | Role::Recorder => {
                unreachable!("{role} is not a role of a trainer's loop")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_per_role_in_the_order_of_the_messages_arrays() {
        let mut pids = PerRole::from_fn(|r| r as u32 * 10);
        pids[Role::Controller] = 7;
        assert_eq!(pids.to_array(), [10, 7, 30]);
        assert_eq!(pids[Role::BehaviourHost], 30);
        let order: Vec<Role> = pids.iter().map(|(r, _)| r).collect();
        assert_eq!(order, ROLES);
        assert_eq!(pids.map(|p| p + 1).to_array(), [11, 8, 31]);
    }
}
