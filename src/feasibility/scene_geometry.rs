//! What a clearance query needs of a sample: boundary rings and the boxes at each label step.

use crate::geometry::{Obb, Region};
use crate::scene::{LABEL_STEPS, Sample, frame_of_step};

#[derive(Clone, Debug)]
pub struct SceneGeometry {
    pub region: Region,
    /// Boxes present at each label step 0..=8 (agents and static objects alike).
    pub boxes: [Vec<Obb>; LABEL_STEPS],
}

impl SceneGeometry {
    pub fn new(sample: &Sample) -> Self {
        let region = Region::new(&sample.map.drivable);
        let boxes = std::array::from_fn(|step| {
            sample
                .agents
                .iter()
                .filter_map(|a| a.at(frame_of_step(step)).map(|s| Obb::centered(s.pose, a.length, a.width)))
                .collect()
        });
        Self { region, boxes }
    }
}
