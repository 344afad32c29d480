//! The checks of a model's metadata: the document on its own ([`ModelMeta::validate`],
//! run by [`ModelMeta::from_json`]) and against the model's tensors
//! ([`ModelMeta::check_io`]).

use super::{
    CHANNELS, INPUT_NAME, MAX_CELLS, MetaError, ModelMeta, Precision, SCHEMA_VERSION, Shape,
};

impl ModelMeta {
    /// Checks the document on its own.
    pub fn validate(&self) -> Result<(), MetaError> {
        let bad = |m: String| Err(MetaError::Invalid(m));
        if self.schema != SCHEMA_VERSION {
            return bad(format!(
                "schema is {}, this build reads {SCHEMA_VERSION}",
                self.schema
            ));
        }
        let r = &self.bev.region;
        let finite = [r.x_min, r.x_max, r.y_min, r.y_max, r.z_min, r.z_max]
            .iter()
            .all(|v| v.is_finite());
        if !finite || r.x_min >= r.x_max || r.y_min >= r.y_max || r.z_min >= r.z_max {
            return bad(format!("bev.region is empty or not finite: {r:?}"));
        }
        if self.bev.rows == 0 || self.bev.cols == 0 {
            return bad("bev.rows and bev.cols must be positive".into());
        }
        // Fewer than MAX_CELLS cells also keeps each side below 2^24, where the encoder's
        // f32 cell coordinates stop counting exactly (`BevEncoder::new` refuses those).
        if self.bev.rows.saturating_mul(self.bev.cols) >= MAX_CELLS {
            return bad(format!(
                "bev grid {}x{} has {MAX_CELLS} cells or more",
                self.bev.rows, self.bev.cols
            ));
        }
        if self.bev.channels != CHANNELS {
            return bad(format!(
                "bev.channels is {:?}, expected {:?}",
                self.bev.channels, CHANNELS
            ));
        }
        if self.classes.is_empty() {
            return bad("classes is empty".into());
        }
        for c in &self.classes {
            if c.name.is_empty() || !(c.height.is_finite() && c.height > 0.0) {
                return bad(format!(
                    "class {:?} needs a name and a positive height",
                    c.name
                ));
            }
            if !c.z_center.is_finite() {
                return bad(format!("class {:?} has a non-finite z_center", c.name));
            }
        }
        if self.heads.is_empty() {
            return bad("heads is empty".into());
        }
        for h in &self.heads {
            if h.output.is_empty() {
                return bad("a head has an empty output name".into());
            }
            if h.stride == 0
                || !self.bev.rows.is_multiple_of(h.stride)
                || !self.bev.cols.is_multiple_of(h.stride)
            {
                return bad(format!(
                    "head {:?}: stride {} does not divide the {}x{} grid",
                    h.output, h.stride, self.bev.rows, self.bev.cols
                ));
            }
            if h.anchors.is_empty() {
                return bad(format!("head {:?} has no anchors", h.output));
            }
            if h.anchors
                .iter()
                .any(|a| !(a.w.is_finite() && a.l.is_finite() && a.w > 0.0 && a.l > 0.0))
            {
                return bad(format!("head {:?} has a non-positive anchor", h.output));
            }
        }
        if let Some((name, ap)) = self.provenance.ap.iter().find(|(_, v)| !v.is_finite()) {
            // JSON has no infinity: such a value would not survive `to_json`.
            return bad(format!(
                "provenance.ap {name:?} is not a finite number: {ap}"
            ));
        }
        let t = &self.defaults;
        if !(0.0..=1.0).contains(&t.score) || !(0.0..=1.0).contains(&t.nms_iou) {
            return bad("defaults.score and defaults.nms_iou must lie in [0, 1]".into());
        }
        if let Some(c) = self
            .classes
            .iter()
            .find(|c| c.score.is_some_and(|s| !(0.0..=1.0).contains(&s)))
        {
            return bad(format!(
                "classes[{:?}].score must lie in [0, 1], got {:?}",
                c.name, c.score
            ));
        }
        if t.pre_nms_top_k < t.max_detections {
            return bad("defaults.pre_nms_top_k must be at least max_detections".into());
        }
        if t.max_detections == 0 {
            return bad("defaults.max_detections must be positive".into());
        }
        if self
            .quantization
            .as_ref()
            .is_some_and(|q| q.precision == Precision::Fp32)
        {
            return bad("quantization.precision is fp32: a float model has no quantization".into());
        }
        Ok(())
    }

    /// Checks the document against the model's tensors: one input `bev`
    /// `[batch, 3, rows, cols]` and, for every head, an output
    /// `[batch, A·(7+C), rows/stride, cols/stride]`. Dynamic axes match anything.
    pub fn check_io(
        &self,
        inputs: &[(String, Shape)],
        outputs: &[(String, Shape)],
    ) -> Result<(), MetaError> {
        let mismatch = |m: String| Err(MetaError::Mismatch(m));
        let [(name, shape)] = inputs else {
            return mismatch(format!(
                "expected exactly one input `{INPUT_NAME}`, found {:?}",
                inputs.iter().map(|(n, _)| n).collect::<Vec<_>>()
            ));
        };
        if name != INPUT_NAME {
            return mismatch(format!("input is named `{name}`, expected `{INPUT_NAME}`"));
        }
        let want = [None, Some(3), Some(self.bev.rows), Some(self.bev.cols)];
        check_shape(&format!("input `{name}`"), shape, &want)?;
        for head in &self.heads {
            let Some((_, shape)) = outputs.iter().find(|(n, _)| *n == head.output) else {
                return mismatch(format!(
                    "head output `{}` is not among the model outputs {:?}",
                    head.output,
                    outputs.iter().map(|(n, _)| n).collect::<Vec<_>>()
                ));
            };
            let want = [
                None,
                Some(head.channels(self.classes.len())),
                Some(self.bev.rows / head.stride),
                Some(self.bev.cols / head.stride),
            ];
            check_shape(&format!("output `{}`", head.output), shape, &want)?;
        }
        Ok(())
    }
}

fn check_shape(what: &str, shape: &Shape, want: &[Option<usize>]) -> Result<(), MetaError> {
    if shape.len() != want.len() {
        return Err(MetaError::Mismatch(format!(
            "{what} has rank {}, expected {}",
            shape.len(),
            want.len()
        )));
    }
    for (axis, (got, want)) in shape.iter().zip(want).enumerate() {
        if let (Some(got), Some(want)) = (got, want)
            && *got >= 0
            && *got as usize != *want
        {
            return Err(MetaError::Mismatch(format!(
                "{what} axis {axis} is {got}, metadata implies {want}"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::sample;

    #[test]
    fn rejects_bad_documents() {
        let mut m = sample();
        m.heads[0].stride = 7;
        assert!(matches!(m.validate(), Err(MetaError::Invalid(s)) if s.contains("stride 7")));
        let mut m = sample();
        m.schema = 99;
        assert!(m.validate().is_err());
        let mut m = sample();
        m.bev.region.x_max = f32::NAN;
        assert!(m.validate().is_err());
        assert!(matches!(
            ModelMeta::from_json("{\"schema\":1}"),
            Err(MetaError::Json(_))
        ));
    }

    #[test]
    fn checks_tensors() {
        let m = sample();
        let input = vec![("bev".to_string(), vec![None, Some(3), Some(256), Some(512)])];
        let ok = vec![(
            "head16".to_string(),
            vec![None, Some(20), Some(16), Some(32)],
        )];
        m.check_io(&input, &ok).unwrap();
        let wrong = vec![(
            "head16".to_string(),
            vec![None, Some(21), Some(16), Some(32)],
        )];
        let err = m.check_io(&input, &wrong).unwrap_err();
        assert!(err.to_string().contains("axis 1 is 21"), "{err}");
        let missing = vec![(
            "other".to_string(),
            vec![None, Some(20), Some(16), Some(32)],
        )];
        assert!(m.check_io(&input, &missing).is_err());
    }
}
