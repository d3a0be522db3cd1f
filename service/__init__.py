"""ehfdi supervisory service: controller, detectors, isolation, accommodation and runtime.

Never imports sim_node (except the CLI subcommands that run the simulator): a real valve
ECU must be able to replace the simulator.
"""
