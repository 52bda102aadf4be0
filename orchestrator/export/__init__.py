"""What leaves the repository: the FMUs (:mod:`.build`, with the native loader of :mod:`.native_loader`), the
SSP archive of a closed loop (:mod:`.ssp`) and the FMU Cross-Check files (:mod:`.crosscheck`)."""
