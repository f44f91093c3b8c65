//! Path annotation (seed 004 §III-C): evidence found along a driven path (markings, road text,
//! vertical signs, auxiliary detections) becomes behavioural nodes — stop at junction, stop at
//! traffic light, yield at roundabout, … — by the seed's iteration:
//!
//! 1. pick an anchor: the first piece of evidence (by along-path distance) of the best tier
//!    (horizontal marking → horizontal text → vertical sign without a distance panel);
//! 2. choose the anchor's node type: the first declared `node` listing the anchor's class whose
//!    `require` windows all contain evidence and whose `unless` windows contain none (this is how a
//!    stop line is refined by a traffic light ahead);
//! 3. aggregate: every remaining piece of evidence of a `support` class inside its window
//!    (relative to the anchor) joins the node; an advance sign (one with a panel distance `d`)
//!    joins when `s + d` lands within its class's tolerance of the anchor;
//! 4. annotate: the node is placed at the anchor plus the node's `place` offset, with confidence
//!    `1 − (1 − tier confidence)·(1 − gain)^supports`;
//! 5. remove the evidence used and repeat until none can anchor. What is left (auxiliary
//!    detections nothing needed, advance signs whose target was never seen) is reported unused.
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TierInfo {
    pub name: String,
    /// Lower ranks anchor first.
    pub rank: f64,
    /// Base confidence of a node anchored by evidence of this tier.
    pub confidence: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvidenceClass {
    pub name: String,
    /// Index into `tiers`; `None` = auxiliary (refines, never anchors).
    pub tier: Option<usize>,
    /// Advance signs of this class (with a panel distance) match their target within this tolerance (m).
    pub advance_tolerance: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindowCond {
    /// Index into `evidence`.
    pub class: usize,
    /// Along-path window relative to the anchor (m; negative = before it).
    pub lo: f64,
    pub hi: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeType {
    pub name: String,
    pub anchors: Vec<usize>,
    pub supports: Vec<WindowCond>,
    pub requires: Vec<WindowCond>,
    pub unless: Vec<WindowCond>,
    /// Nominal placement offset from the anchor (m).
    pub place: f64,
    /// Validity window of a placed node relative to the true element (m), for evaluation.
    pub validity: Option<(f64, f64)>,
    pub group: Option<String>,
}

/// The compiled annotation part of a rule file.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct AnnotationProgram {
    pub tiers: Vec<TierInfo>,
    pub evidence: Vec<EvidenceClass>,
    pub nodes: Vec<NodeType>,
    pub groups: Vec<(String, Vec<String>)>,
    /// Confidence gained per supporting item.
    pub gain: f64,
}

/// One piece of evidence along the path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evidence {
    pub class: String,
    /// Along-path distance (m).
    pub s: f64,
    /// Lateral offset from the path (m, left positive).
    pub lateral: f64,
    /// Distance written on an additional panel ("STOP 150 m"), when one was read.
    pub panel_distance: Option<f64>,
}

impl Evidence {
    pub fn new(class: &str, s: f64) -> Evidence {
        Evidence { class: class.to_string(), s, lateral: 0.0, panel_distance: None }
    }
    pub fn with_panel(mut self, d: f64) -> Evidence {
        self.panel_distance = Some(d);
        self
    }
    pub fn at_lateral(mut self, l: f64) -> Evidence {
        self.lateral = l;
        self
    }
}

/// One annotated node.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PathNode {
    pub node_type: String,
    pub group: Option<String>,
    /// Along-path position of the node (m).
    pub s: f64,
    pub confidence: f64,
    /// Index (into the input) of the anchoring evidence.
    pub anchor: usize,
    /// Indices of all evidence used, anchor first, then in input order.
    pub evidence: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Annotation {
    /// Nodes in along-path order.
    pub nodes: Vec<PathNode>,
    /// Evidence no node used (input indices, ascending).
    pub unused: Vec<usize>,
}

impl AnnotationProgram {
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    fn evidence_index(&self, name: &str) -> Option<usize> {
        self.evidence.iter().position(|e| e.name == name)
    }

    /// Runs the seed-004 iteration over `items`. Deterministic: ties break by input order.
    pub fn annotate(&self, items: &[Evidence]) -> Annotation {
        let class_of: Vec<Option<usize>> = items.iter().map(|e| self.evidence_index(&e.class)).collect();
        let mut left: Vec<bool> = items.iter().map(|e| e.s.is_finite()).collect();
        let mut nodes = Vec::new();
        // Tier order: by rank, then declaration.
        let mut tier_order: Vec<usize> = (0..self.tiers.len()).collect();
        tier_order.sort_by(|a, b| self.tiers[*a].rank.total_cmp(&self.tiers[*b].rank).then(a.cmp(b)));
        let in_window = |i: usize, anchor_s: f64, w: &WindowCond, left: &[bool]| {
            left[i] && class_of[i] == Some(w.class) && {
                let d = items[i].s - anchor_s;
                d >= w.lo && d <= w.hi
            }
        };
        loop {
            // 1. anchor selection
            let mut anchor = None;
            'tiers: for &t in &tier_order {
                let mut best: Option<usize> = None;
                for i in 0..items.len() {
                    let Some(c) = class_of[i] else { continue };
                    if !left[i] || self.evidence[c].tier != Some(t) || items[i].panel_distance.is_some() {
                        continue;
                    }
                    if !self.nodes.iter().any(|n| n.anchors.contains(&c)) {
                        continue;
                    }
                    if best.is_none_or(|b| items[i].s < items[b].s) {
                        best = Some(i);
                    }
                }
                if let Some(b) = best {
                    anchor = Some((b, t));
                    break 'tiers;
                }
            }
            let Some((a, tier)) = anchor else { break };
            let ac = class_of[a].expect("anchor has a class");
            let anchor_s = items[a].s;
            left[a] = false;
            // 2. node type (refinement by require/unless)
            let node = self.nodes.iter().find(|n| {
                n.anchors.contains(&ac)
                    && n.requires.iter().all(|w| (0..items.len()).any(|i| in_window(i, anchor_s, w, &left)))
                    && !n.unless.iter().any(|w| (0..items.len()).any(|i| in_window(i, anchor_s, w, &left)))
            });
            let Some(node) = node else { continue };
            // 3. aggregation of redundant evidence and advance signs
            let mut used = vec![a];
            for i in 0..items.len() {
                if !left[i] {
                    continue;
                }
                let Some(c) = class_of[i] else { continue };
                let windows = node.supports.iter().chain(&node.requires);
                let hit = match items[i].panel_distance {
                    Some(d) => {
                        let tol = self.evidence[c].advance_tolerance.unwrap_or(0.0);
                        (node.anchors.contains(&c) || node.supports.iter().any(|w| w.class == c))
                            && (items[i].s + d - anchor_s).abs() <= tol
                    }
                    None => windows.clone().any(|w| in_window(i, anchor_s, w, &left)),
                };
                if hit {
                    used.push(i);
                }
            }
            for &i in &used {
                left[i] = false;
            }
            // 4. annotation and confidence
            let base = self.tiers[tier].confidence;
            let supports = (used.len() - 1) as i32;
            let confidence = 1.0 - (1.0 - base) * (1.0 - self.gain).powi(supports);
            nodes.push(PathNode {
                node_type: node.name.clone(),
                group: node.group.clone(),
                s: anchor_s + node.place,
                confidence,
                anchor: a,
                evidence: {
                    let mut rest: Vec<usize> = used[1..].to_vec();
                    rest.sort_unstable();
                    std::iter::once(a).chain(rest).collect()
                },
            });
        }
        nodes.sort_by(|x, y| x.s.total_cmp(&y.s).then(x.anchor.cmp(&y.anchor)));
        let used: std::collections::BTreeSet<usize> = nodes.iter().flat_map(|n| n.evidence.iter().copied()).collect();
        let unused = (0..items.len()).filter(|i| !used.contains(i)).collect();
        Annotation { nodes, unused }
    }
}
