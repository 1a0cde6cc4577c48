"""What-if comparisons of two run folders (``tolerance diff``): what each folder is checked for
before it is used (:mod:`.inputs`), paired intervals on common random numbers (:mod:`.intervals`)
and the comparison itself (:mod:`.compare`)."""
