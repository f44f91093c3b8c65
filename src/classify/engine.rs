//! What assembly needs from a rule program, as a small trait: the classifier stays independent
//! of the rule compiler's internals, and tests can drive it with a hand-written engine.
use crate::features::FeatureVector;
use crate::model::MarkingClass;

/// Output metadata of one rule-file class.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassMeta {
    pub name: String,
    pub output: MarkingClass,
    pub layer: String,
    pub rule_id: String,
}

pub trait RuleEngine: Sync {
    /// Standard id written into every candidate (e.g. `TW-MOTC`).
    fn standard(&self) -> String;
    fn class_count(&self) -> usize;
    fn class_meta(&self, class: usize) -> ClassMeta;
    /// The winning class and its confidence, or `None` when no class matches.
    fn decide(&self, f: &FeatureVector) -> Option<(usize, f64)>;
    /// Derived attributes (e.g. `style`, `color`) of a piece of `class`.
    fn attributes(&self, class: usize, f: &FeatureVector) -> Vec<(String, String)>;
    /// How pieces of `class` group into one marking (`group within …` in the rule file);
    /// `None`: each piece stands alone.
    fn group(&self, _class: usize) -> Option<crate::rules::GroupSpec> {
        None
    }
}

/// The compiled rule language is the engine the pipeline uses.
impl RuleEngine for crate::rules::RuleSet {
    fn standard(&self) -> String {
        crate::rules::RuleSet::standard(self).id.clone()
    }
    fn class_count(&self) -> usize {
        self.classes().len()
    }
    fn class_meta(&self, class: usize) -> ClassMeta {
        let c = &self.classes()[class];
        ClassMeta { name: c.name.clone(), output: c.output, layer: c.layer.clone(), rule_id: c.rule_id.clone() }
    }
    fn decide(&self, f: &FeatureVector) -> Option<(usize, f64)> {
        self.classify(f).map(|d| (d.class, d.confidence))
    }
    fn attributes(&self, class: usize, f: &FeatureVector) -> Vec<(String, String)> {
        self.derive(class, f)
    }
    fn group(&self, class: usize) -> Option<crate::rules::GroupSpec> {
        crate::rules::RuleSet::group(self, class)
    }
}
