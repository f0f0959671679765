//! The checks an episode passes before [`super::DatasetWriter`] writes any of it: shapes, task index,
//! finite values and one image size per dataset.

use tempo_core::{Error, Result, check_finite};

use super::{DatasetMeta, Episode};

/// Shape of the images of a dataset (fixed by its first episode).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ImageShape {
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) channels: usize,
}

/// Checks episode number `index` against the metadata and the image shape of the episodes before it
/// (`fixed`, `None` before the first); returns its frame count and image shape.
pub(super) fn check_episode(
    meta: &DatasetMeta,
    fixed: Option<Option<ImageShape>>,
    index: usize,
    ep: &Episode,
) -> Result<(usize, Option<ImageShape>)> {
    let (sd, ad) = (meta.state_dim(), meta.action_dim());
    if ep.states.is_empty() || !ep.states.len().is_multiple_of(sd) {
        return Err(Error::Shape {
            what: format!("episode {index}: states length (a multiple of state dim {sd})"),
            expected: ep.states.len().div_ceil(sd).max(1) * sd,
            got: ep.states.len(),
            hint: "pass frames * state_dim values, one row per frame, at least one frame",
        });
    }
    let frames = ep.states.len() / sd;
    if ep.actions.len() != frames * ad {
        return Err(Error::Shape {
            what: format!("episode {index}: actions length (frames {frames} * action dim {ad})"),
            expected: frames * ad,
            got: ep.actions.len(),
            hint: "every frame needs one state row and one action row",
        });
    }
    if ep.task_index >= meta.tasks.len() {
        return Err(Error::config(
            "episode.task_index",
            format!(
                "is {} in episode {index} but the dataset has {} task(s); add the task to DatasetMeta::tasks",
                ep.task_index,
                meta.tasks.len()
            ),
        ));
    }
    check_finite(&format!("episode {index} states"), &ep.states)?;
    check_finite(&format!("episode {index} actions"), &ep.actions)?;
    if let Some(ts) = &ep.timestamps {
        if ts.len() != frames {
            return Err(Error::Shape {
                what: format!("episode {index}: timestamps"),
                expected: frames,
                got: ts.len(),
                hint: "pass one timestamp per frame, or None for frame_index / fps",
            });
        }
        check_finite(&format!("episode {index} timestamps"), ts)?;
    }
    let shape = match &ep.images {
        None => None,
        Some(images) => {
            if images.len() != frames {
                return Err(Error::Shape {
                    what: format!("episode {index}: images"),
                    expected: frames,
                    got: images.len(),
                    hint: "pass one image per frame",
                });
            }
            let first = &images[0];
            let shape = ImageShape { width: first.width, height: first.height, channels: first.channels };
            if shape.channels != 3 || shape.width == 0 || shape.height == 0 {
                return Err(Error::Shape {
                    what: format!("episode {index}: image channels ({}x{} image)", shape.width, shape.height),
                    expected: 3,
                    got: shape.channels,
                    hint: "LeRobot image features are non-empty RGB images, height x width x 3",
                });
            }
            for (f, im) in images.iter().enumerate() {
                let this = ImageShape { width: im.width, height: im.height, channels: im.channels };
                if this != shape {
                    return Err(Error::Shape {
                        what: format!(
                            "episode {index} frame {f}: image size ({}x{}x{} vs {}x{}x{} at frame 0)",
                            im.height, im.width, im.channels, shape.height, shape.width, shape.channels
                        ),
                        expected: shape.width * shape.height * shape.channels,
                        got: im.width * im.height * im.channels,
                        hint: "every image of a dataset has the same height, width and channels",
                    });
                }
                if im.data.len() != im.width * im.height * im.channels {
                    return Err(Error::Shape {
                        what: format!("episode {index} frame {f}: image bytes (height x width x channels)"),
                        expected: im.width * im.height * im.channels,
                        got: im.data.len(),
                        hint: "Image::data holds height * width * channels bytes, row-major",
                    });
                }
            }
            Some(shape)
        }
    };
    if let Some(fixed) = fixed
        && fixed != shape
    {
        let describe = |s: Option<ImageShape>| match s {
            None => "no images".to_owned(),
            Some(s) => format!("{}x{}x{} images", s.height, s.width, s.channels),
        };
        return Err(Error::config(
            "episode.images",
            format!(
                "episode {index} has {} but episode 0 had {}; every episode of a dataset has images of \
                 one size, or none has images",
                describe(shape),
                describe(fixed)
            ),
        ));
    }
    Ok((frames, shape))
}
