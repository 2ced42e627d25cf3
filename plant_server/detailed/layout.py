"""Layout of the detailed model's state and parameter arrays (shared by the numba kernels).

The state is one 2-D array ``X[NV, n_gen]`` (row = variable, column = machine); every machine carries every
row, unused rows (e.g. the DC1A rows under a static exciter) have zero derivative and stay at their initial
value. The parameters are one 2-D array ``P[NP, n_gen]`` of floats (model selectors are stored as floats too).
Flat arrays keep the kernels simple and let numba compile one function for every model combination.

Units: angles in rad, speed deviation ``DW`` in electrical rad/s (as the classical model), voltages/currents/
powers in pu on the 100 MVA system base, time constants in s.
"""

# ---------------------------------------------------------------- state rows
DELTA = 0      # rotor (q-axis) angle in the synchronous frame, rad
DW = 1         # speed deviation, rad/s (electrical)
EQ1 = 2        # e'_q   d-axis field flux (transient emf behind x'_d)
ED1 = 3        # e'_d   q-axis transient emf (first q-axis rotor circuit)
PSIKD = 4      # psi_kd d-axis damper flux (GENROU only)
PSIKQ = 5      # psi_kq q-axis damper flux (GENROU only; PSS/E sign convention, see machines.py)
VM = 6         # exciter voltage transducer output
XLL = 7        # exciter lead-lag state
VR = 8         # exciter regulator output (static exciter: E_fd itself)
EFD = 9        # DC1A exciter output E_fd (DC machine state)
XVF = 10       # DC1A rate-feedback state
PSS0 = 11      # 6 PSS rows: PSS4B (L1, L2, I1, I2, H1, H2); PSS1A (washout, lead-lag 1, lead-lag 2)
GOV1 = 17      # TGOV1 valve position
GOV2 = 18      # TGOV1 lead-lag state
NV = 19

# ---------------------------------------------------------------- parameter rows
_names = [
    # machine
    "MODEL",            # 0 = GENROU (sub-transient, 6th order), 1 = two-axis (4th order), 2 = classical (GENCLS)
    "XD", "XQ", "XD1", "XQ1", "XD2", "XQ2", "XL", "TD10", "TQ10", "TD20", "TQ20",
    "GD1", "GQ1", "GD2", "GQ2",          # GENROU coefficients (machines.py)
    "XDI", "XQI",                        # reactances at the network interface (x''_d, x''_q or x'_d, x'_q)
    "XN", "KAPPA",                       # Norton reactance (harmonic mean) and saliency correction coefficient
    "M", "D", "PM0",                     # 2H/omega_s (pu s^2/rad), damping (pu/(rad/s)), P_m setpoint (pu)
    # exciter
    "EXC",              # 0 = none (constant E_fd), 1 = static (SimPowerSystems / SEXS / EXST1 / ESST1A), 2 = DC1A / IEEEX1
    "TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF", "SATA", "SATB", "VREF", "EFD0",
    # stabiliser
    "PSS",              # 0 = none, 1 = PSS4B (MB-PSS), 2 = PSS1A
    "KL", "KI", "KH", "AL", "BL", "AI", "BI", "AH", "BH", "VLMAX", "VIMAX", "VHMAX", "VSMAX",
    "KS", "TW", "T1", "T2", "T3", "T4",
    # governor
    "GOV",              # 0 = none (P_m constant), 1 = TGOV1
    "KGOV", "GT1", "GT2", "GT3", "GVMAX", "GVMIN", "GDT",
    # added for the PSS/E dyr models (exciters.py, pss.py); zero = the behaviour of the rows above
    "ESCALE",           # static exciter: 1 = output clip [EMIN, EMAX] multiplied by V_t (EXST1, ESST1A)
    "EMAX", "EMIN",     # static exciter: output clip of E_fd (SEXS / ieee39: = VRMAX, VRMIN)
    "VILIM", "VIMAX", "VIMIN",   # 1: input limiter on the error signal (EXST1, ESST1A)
    "VSMIN",            # PSS1A / IEEEST: lower output limit (-VSMAX unless the dyr says otherwise)
    "VBIMAX",           # PSS4B intermediate-band limit (its own row: "VIMAX" is the exciter's input limit)
]
P_MODEL = 0
P_XD = 1
P_XQ = 2
P_XD1 = 3
P_XQ1 = 4
P_XD2 = 5
P_XQ2 = 6
P_XL = 7
P_TD10 = 8
P_TQ10 = 9
P_TD20 = 10
P_TQ20 = 11
P_GD1 = 12
P_GQ1 = 13
P_GD2 = 14
P_GQ2 = 15
P_XDI = 16
P_XQI = 17
P_XN = 18
P_KAPPA = 19
P_M = 20
P_D = 21
P_PM0 = 22
P_EXC = 23
P_TR = 24
P_KA = 25
P_TA = 26
P_TB = 27
P_TC = 28
P_VRMAX = 29
P_VRMIN = 30
P_KE = 31
P_TE = 32
P_KF = 33
P_TF = 34
P_SATA = 35
P_SATB = 36
P_VREF = 37
P_EFD0 = 38
P_PSS = 39
P_KL = 40
P_KI = 41
P_KH = 42
P_AL = 43
P_BL = 44
P_AI = 45
P_BI = 46
P_AH = 47
P_BH = 48
P_VLMAX = 49
P_VIMAX = 50
P_VHMAX = 51
P_VSMAX = 52
P_KS = 53
P_TW = 54
P_T1 = 55
P_T2 = 56
P_T3 = 57
P_T4 = 58
P_GOV = 59
P_KGOV = 60
P_GT1 = 61
P_GT2 = 62
P_GT3 = 63
P_GVMAX = 64
P_GVMIN = 65
P_GDT = 66
P_ESCALE = 67
P_EMAX = 68
P_EMIN = 69
P_VILIM = 70
P_VIMAX = 71
P_VIMIN = 72
P_VSMIN = 73
P_VBIMAX = 74
NP = 75
PARAM_NAMES = tuple(_names)

# ---------------------------------------------------------------- auxiliary outputs of the right-hand side
A_PE = 0       # electrical power out of the machine (pu)
A_VT = 1       # terminal voltage magnitude (pu)
A_EFD = 2      # field voltage applied (pu)
A_VS = 3       # stabiliser output (pu)
A_PM = 4       # mechanical power (pu)
A_ID = 5
A_IQ = 6
NA = 7

assert len(PARAM_NAMES) == NP and PARAM_NAMES.index("VSMIN") == P_VSMIN
