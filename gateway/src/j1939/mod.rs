//! The bus's housekeeping (SAE J1939-21 / -81): the address-claim log, the NACK to requests
//! for what we do not send (PGN 59904 -> 59392), the kernel receive filters, and the
//! error-frame log.

pub mod claim_log;
pub mod error_frame_log;
pub mod read_filter;
pub mod request_nack;
