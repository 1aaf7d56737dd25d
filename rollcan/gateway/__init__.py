"""The CAN side: DBC, signal mapping, input checks, the fixed-step loop, the daemon."""
