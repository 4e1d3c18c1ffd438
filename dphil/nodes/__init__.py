"""The bus nodes: controller, plant (and the thruster ECUs in firmware_sim), one implementation
each, driven step by step by a runner; only the transport between them differs."""
