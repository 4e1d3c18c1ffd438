"""The pieces of tools/vcan_guest.py (a QEMU guest with a real vcan0 for the SocketCAN tests)."""
