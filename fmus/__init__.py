"""Plant models of the three exoskeletons: parameter sets, C FMUs, URDFs, Pinocchio views."""
