//! quadd daemon library.
