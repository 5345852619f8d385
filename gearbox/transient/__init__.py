"""Time integration of the equations of motion: the stepper contract and its methods."""
