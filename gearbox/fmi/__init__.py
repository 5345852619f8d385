"""The FMI 2.0 co-simulation FMU: its variables, its build, and running FMUs under FMI masters."""
