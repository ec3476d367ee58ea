//! Checks shared by the fuzz targets and the test suite.
pub mod kernel_check;
pub mod host_check;
