"""The co-simulation: the fmpy master loop (:mod:`.master`) and the same loop without FMI (:mod:`.inprocess`)."""
