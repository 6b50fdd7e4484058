//! Plant: the virtual tractor.
