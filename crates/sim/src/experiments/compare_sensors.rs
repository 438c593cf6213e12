//! The paper's Sec. 4.1 sensor comparison.
