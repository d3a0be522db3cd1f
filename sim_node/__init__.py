"""The simulated servovalve/cylinder node: plant model, sensors, faults and CAN runtime."""
