//! Strapdown navigation client. The navigation library (mechanization, error analysis,
//! the paper's predictions) is the subject of issue #3 and is not written yet; this crate
//! only holds its place in the workspace.
