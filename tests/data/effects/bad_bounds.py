from cannula_cli.api import effect, parameter

BAD = effect("bad_bounds", "bounds that miss the null value", "joints", lambda rho, alpha, v: (rho, alpha),
             [parameter("alpha2_bad_deg", unit="deg", null=0.0, bounds=(1.0, 5.0), scale=0.5)])
