//! The tasks of the suite, one file each.

mod cabinet;
mod common;
mod drawer_stow;
mod open_drawer;
mod peg_in_hole;
mod pick_place;
mod press_button;
mod push;
mod reach;
mod sequence;
mod sort_three;
mod stack;
mod three_in_bin;
mod two_in_bin;

use super::task::TaskDef;

/// Short tasks first, then long ones.
pub static ALL: &[TaskDef] = &[
    reach::DEF,
    push::DEF,
    press_button::DEF,
    open_drawer::DEF,
    pick_place::DEF,
    stack::DEF,
    peg_in_hole::DEF,
    two_in_bin::DEF,
    three_in_bin::DEF,
    sort_three::DEF,
    drawer_stow::DEF,
];
