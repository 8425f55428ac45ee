"""The companion computer: the bridge (decision core and its I/O shell), the MAVLink codec,
signing, and replay of recorded logs."""
