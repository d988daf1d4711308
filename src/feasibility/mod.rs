//! Feasibility labels.
