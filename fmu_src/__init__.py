"""Python sources of the FMUs (the gearbox slave and the signal source), installed with the
package as ``gearbox.fmi.sources``: the FMU build copies them into each FMU."""
