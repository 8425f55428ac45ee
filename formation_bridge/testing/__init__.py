"""Test equipment, not flight code: fault injection on MAVLink links."""
