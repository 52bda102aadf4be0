"""The co-simulation: the fmpy master loop (:mod:`.master`) and the same loop without FMI (:mod:`.inprocess`)."""

INITIAL_INPUTS = ("propagate", "start-values")  # how a host sets the controller's inputs at initialisation: to the
# plant's initial outputs, or not at all (they keep their start values until the first step)
