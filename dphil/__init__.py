"""dphil: hardware-in-the-loop bridge over CAN for dynamically positioned ships."""

__version__ = "0.1.0"
