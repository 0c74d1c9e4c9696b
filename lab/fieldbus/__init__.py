"""Real rigs behind a fieldbus: the CANopen plant (``canopen_plant``) over python-can, the
drives as their EDS says (``drives``), and those drives emulated in front of the simulated
excavator (``emulator``, `lab emulate canopen`). The only package of lab that imports
python-can and canopen, and only when a bus opens."""
