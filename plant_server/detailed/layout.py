"""Layout of the detailed model's state and parameter arrays (shared by the numba kernels), derived from names.

The state is one 2-D array ``X[NV, n_gen]`` (row = variable, column = machine); every machine carries every
row, unused rows (e.g. the DC1A rows under a static exciter) have zero derivative and stay at their initial
value. The parameters are one 2-D array ``P[NP, n_gen]`` of floats. Flat arrays keep the kernels simple and let
numba compile one function for every model combination.

Each name below becomes a module constant: state ``NAME`` = its row of X, parameter ``P_NAME`` = its row of P,
model kind ``<SELECTOR>_<KIND>`` (e.g. ``EXC_DC1A``) = the float stored in the selector row ``P_<SELECTOR>``
(the kind's index in ``KINDS[selector]``). Nothing is numbered by hand: a row is added by adding its name.

Units: angles in rad, speed deviation ``DW`` in electrical rad/s (as the classical model), voltages/currents/
powers in pu on the 100 MVA system base, time constants in s.
"""

# ---------------------------------------------------------------- state rows, by family
STATES = {
    "machine": (
        "DELTA",       # rotor (q-axis) angle in the synchronous frame, rad
        "DW",          # speed deviation, rad/s (electrical)
        "EQ1",         # e'_q   d-axis field flux (transient emf behind x'_d)
        "ED1",         # e'_d   q-axis transient emf (first q-axis rotor circuit)
        "PSIKD",       # psi_kd d-axis damper flux (GENROU only)
        "PSIKQ",       # psi_kq q-axis damper flux (GENROU only; PSS/E sign convention, see machines.py)
    ),
    "exciter": (
        "VM",          # voltage transducer output
        "XLL",         # lead-lag state
        "VR",          # regulator output (static exciter: E_fd itself)
        "EFD",         # DC1A output E_fd (DC machine state)
        "XVF",         # DC1A rate-feedback state
        "XVM",         # ESST3A inner-loop regulator output V_M
    ),
    # PSS4B (L1, L2, I1, I2, H1, H2); PSS1A (washout, lead-lag 1, lead-lag 2); ST2CUT (input lag, -, washout,
    # lead-lags 1..3): addressed as PSS0 + r
    "pss": tuple(f"PSS{r}" for r in range(6)),
    "governor": (
        "GOV1",        # TGOV1 valve position;   IEEEG1 speed lead-lag state
        "GOV2",        # TGOV1 lead-lag state;   IEEEG1 valve position (integrator)
        "GOV3", "GOV4", "GOV5", "GOV6",         # IEEEG1 turbine stages (lags T4, T5, T6, T7)
        # IEESGO: GOV1 speed lag T1, GOV2 lead-lag T2/T3, GOV3..GOV5 lags T4, T5, T6;  HYGOV: GOV1 filter e,
        # GOV2 desired gate c, GOV3 gate g, GOV4 flow q;  GAST: GOV1 valve (T1), GOV2 lag T2, GOV3 load-limit lag T3
        # (governor_psse.py)
    ),
    # inverter-based unit at the column's bus (renewables.py; ibr branch)
    "ibr": (
        "IB_VF",       # REECA1 s0: voltage filter
        "IB_IQF",      # REECA1 s4: Q/V filter (constant-Q mode)
        "IB_IP",       # REGCA1 S0: active current
        "IB_IQ",       # REGCA1 S1: reactive current
        "IB_VL",       # REGCA1 S2: LVPL voltage filter
        "IB_PFLT",     # REECA1 pfilt: P reference lag (ANDES's tpfilt; IB_TPFILT = 0: none, as PSS/E)
        "IB_PORD",     # REECA1 s5: P_ord (lag T_pord, rate dPmin..dPmax, held in PMIN..PMAX, frozen in a dip)
    ),
    # plant controller of the column's inverter-based unit (plant_control.py: REPCA1)
    "plant": (
        "PC_S0",       # s0 (RefFlag 1: V filter) or s1 (RefFlag 0: Q_line filter), T_fltr
        "PC_S2",       # s2: V/Q PI integrator (tracking anti-windup, frozen below V_frz)
        "PC_S3",       # s3: lead-lag T_ft/T_fv state; its output is Q_ext
        "PC_S4",       # s4: P_line filter T_p
        "PC_S5",       # s5: P PI integrator (tracking anti-windup)
        "PC_S6",       # s6: lag T_g; its output is P_ext
        "PC_FL",       # bus-frequency measurement: angle lag T_f (ANDES BusFreq L)
        "PC_FW",       # bus-frequency measurement: washout T_w state (ANDES BusFreq WO)
    ),
}

# ---------------------------------------------------------------- model kinds: selector row -> kinds, in code order
KINDS = {
    "MODEL": ("genrou",     # sub-transient, 6th order
              "twoaxis",    # 4th order
              "gencls"),    # classical (GENCLS of a dyr case)
    "EXC": ("none",         # constant E_fd
            "static",       # SimPowerSystems / SEXS / EXST1 / ESST1A
            "dc1a",         # DC1A / IEEEX1 / IEEET1
            "esst3a"),      # ESST3A (compound source, inner field-voltage loop)
    "PSS": ("none", "pss4b", "pss1a",       # the order of dess.config.scenario.PSS_TYPES
            "st2cut"),                      # a dyr's ST2CUT record (speed input)
    "GOV": ("none", "tgov1", "ieeeg1",
            "ieesgo", "hygov", "gast"),     # dyr records only (governor_psse.py)
    "IBR": ("none", "regca1"),              # inverter-based unit (REGCA1 + REECA1) at the bus; ibr branch
    "PC": ("none", "repca1"),               # its plant controller (a dyr REPCA1 record; plant_control.py)
}

# ---------------------------------------------------------------- parameter rows, by family
PARAMS = {
    "machine": (
        "MODEL",                             # selector (KINDS["MODEL"])
        "XD", "XQ", "XD1", "XQ1", "XD2", "XQ2", "XL", "TD10", "TQ10", "TD20", "TQ20",
        "GD1", "GQ1", "GD2", "GQ2",          # GENROU coefficients (machines.py)
        "XDI", "XQI",                        # reactances at the network interface (x''_d, x''_q or x'_d, x'_q)
        "XN", "KAPPA",                       # Norton reactance (harmonic mean) and saliency correction coefficient
        "M", "D", "PM0",                     # 2H/omega_s (pu s^2/rad), damping (pu/(rad/s)), P_m setpoint (pu)
        "MSA", "MSB",                        # saturation S_e(psi) = MSB (psi - MSA)^2 / psi for psi > MSA (MSB = 0: none)
        "GQD",                               # its q-axis share (x_q - x_l)/(x_d - x_l) (GENROU; 0: GENSAL)
        "SATD",                              # 1: S_e of |psi''_d| (GENSAL), 0: of |psi''| (GENROU)
    ),
    "exciter": (
        "EXC",                               # selector (KINDS["EXC"])
        "TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF", "SATA", "SATB", "VREF", "EFD0",
        # options for the PSS/E dyr models (exciters.py); zero = the behaviour of the rows above
        "ESCALE",           # static exciter: 1 = output clip [EMIN, EMAX] multiplied by V_t (EXST1, ESST1A)
        "EMAX", "EMIN",     # static exciter: output clip of E_fd (SEXS / ieee39: = VRMAX, VRMIN)
        "VILIM", "VIMAX", "VIMIN",   # 1: input limiter on the error signal (EXST1, ESST1A, ESST3A)
        "VRSCALE",          # DC1A type: 1 = regulator limits [VRMIN, VRMAX] multiplied by V_t (ESDC2A)
        # ESST3A (exciters.py): inner loop K_M/(1 + s T_M) in [V_MMIN, V_MMAX], feedback K_G E_fd <= V_GMAX,
        # source V_E = |K_P e^{j theta_P} V + j (K_I + K_P e^{j theta_P} X_L) I| (KP3R + j KP3I = K_P e^{j theta_P}),
        # rectifier loading K_C, V_B <= V_BMAX
        "KM", "TM", "VMMAX", "VMMIN", "KG", "VGMAX", "KP3R", "KP3I", "KI3", "XL3", "KC3", "VBMAX",
    ),
    "pss": (
        "PSS",                               # selector (KINDS["PSS"])
        "PSSIN",                             # input: 0 = speed deviation (pu), 1 = P_e on the machine base (IEEEST MODE 3)
        "PSSZ",                              # S_b / M_B (the machine-base conversion of PSSIN = 1)
        "KL", "KI", "KH", "AL", "BL", "AI", "BI", "AH", "BH",
        "VLMAX", "VBIMAX", "VHMAX",          # PSS4B band limits (VBIMAX: "VIMAX" is the exciter's input limit)
        "VSMAX", "VSMIN",                    # output limits (PSS1A / IEEEST: VSMIN = -VSMAX unless the dyr says)
        "KS", "TW", "T1", "T2", "T3", "T4",
        # ST2CUT: input gain K1 and lag T1, washout T3 s/(1 + s T4), lead-lags T5/T6, T7/T8, T9/T10
        "SK1", "STL1", "ST3", "ST4", "ST5", "ST6", "ST7", "ST8", "ST9", "ST10",
    ),
    "governor": (
        "GOV",                               # selector (KINDS["GOV"])
        "KGOV", "GT1", "GT2", "GT3", "GVMAX", "GVMIN", "GDT",     # TGOV1: 1/R, T1..T3, V_MAX, V_MIN, D_t
        # IEEEG1: KGOV = K, GT1 = T1 (lag), GT2 = T2 (lead), GT3 = T3, GVMAX/GVMIN = PMAX/PMIN, and
        "GUO", "GUC", "GT4", "GT5", "GT6", "GT7", "GK1", "GK3", "GK5", "GK7",
        "GREF",                              # IEEEG1 valve reference (the initial valve position)
        # governor_psse.py (GREF: each one's reference, set at initialisation):
        # IEESGO: KGOV = K1, GT1..GT6 = T1..T6, GVMAX/GVMIN = PMAX/PMIN, and its fractions K2, K3
        "GSK2", "GSK3",
        # HYGOV, on the machine base: GT1 = Tf, GT2 = Tr, GT3 = Tg, GT4 = Tw, GVMAX/GVMIN = GMAX/GMIN, GDT = Dturb,
        # permanent droop R, temporary droop r, gate velocity limit VELM, turbine gain At, no-load flow qNL, and
        # GZI = M_B/S_b (its P_m times GZI is on the system base)
        "GR", "GRT", "GVELM", "GAT", "GQNL", "GZI",
        # GAST: KGOV = 1/R, GT1..GT3 = T1..T3, GVMAX/GVMIN = VMAX/VMIN, GDT = Dturb, load limit AT, its gain KT
        "GLIM", "GKT",
    ),
    # inverter-based unit (renewables.py; ibr branch): REGCA1 then REECA1 data on the system base
    "ibr": (
        "IBR",                               # selector (KINDS["IBR"])
        "IB_P0", "IB_Q0", "IB_PMIN", "IB_PMAX",
        "IB_TPFILT", "IB_TPORD", "IB_DPMAX", "IB_DPMIN", "IB_QMAX", "IB_QMIN",   # P path and Q_ref limits (REPCA1 drives them)
        "IB_TG", "IB_RRPWR", "IB_BRKPT", "IB_ZEROX", "IB_LVPLSW", "IB_KLVPL", "IB_VOLIM", "IB_LVPNT1", "IB_LVPNT0",
        "IB_IOLIM", "IB_TFLTR", "IB_KHV", "IB_IQRMAX", "IB_IQRMIN",
        "IB_VDIP", "IB_VUP", "IB_TRV", "IB_DBD1", "IB_DBD2", "IB_KQV", "IB_VREF0", "IB_TIQ", "IB_IMAX",
        "IB_ZDL", "IB_VQ1", "IB_VQ2", "IB_VQ3", "IB_VQ4", "IB_IQ1", "IB_IQ2", "IB_IQ3", "IB_IQ4",
    ),
    # REPCA1 (plant_control.py), system base; columns of the measured buses (-1: none)
    "plant": (
        "PC",                                # selector (KINDS["PC"])
        "PC_CB", "PC_C1", "PC_C2",           # column of the regulated bus; of the branch's BUS1, BUS2 (-1: no branch)
        "PC_ISIGN", "PC_R", "PC_X",          # +1 unit at BUS1, -1 at BUS2; the branch's series r, x (pu)
        "PC_VCF", "PC_REFF", "PC_FF",        # VCFlag, RefFlag, Fflag
        "PC_TFLTR", "PC_KP", "PC_KI", "PC_TFT", "PC_TFV", "PC_VFRZ", "PC_RC", "PC_XC", "PC_KC",
        "PC_EMAX", "PC_EMIN", "PC_DBD1", "PC_DBD2", "PC_QMAX", "PC_QMIN",
        "PC_KPG", "PC_KIG", "PC_TP", "PC_FDBD1", "PC_FDBD2", "PC_FEMAX", "PC_FEMIN", "PC_PMAX", "PC_PMIN",
        "PC_TG", "PC_DDN", "PC_DUP",
        "PC_KQS", "PC_KSG",                  # tracking gains of the PI anti-windup (ANDES kqs, ksg)
        "PC_TFB", "PC_TWB",                  # bus-frequency measurement T_f, T_w (ANDES BusFreq defaults)
        "PC_VREF0", "PC_QREF0", "PC_PREF0", "PC_A0",   # at the equilibrium: V_ref, Q_line0, P_line0, bus angle
    ),
}

# ---------------------------------------------------------------- auxiliary outputs of the right-hand side
AUX = (
    "A_PE",        # electrical power out of the machine (pu)
    "A_VT",        # terminal voltage magnitude (pu)
    "A_EFD",       # field voltage applied (pu)
    "A_VS",        # stabiliser output (pu)
    "A_PM",        # mechanical power (pu)
    "A_ID",
    "A_IQ",
    "A_VD",        # terminal voltage in the rotor frame (pu)
    "A_VQ",
    "A_PI",        # active power of the column's inverter-based unit (pu; ibr branch)
    "A_QI",        # its reactive power (pu)
)


def _number(names, prefix="") -> dict[str, int]:
    out = {}
    for k, name in enumerate(names):
        if prefix + name in out:
            raise AssertionError(f"layout: {prefix + name} declared twice")
        out[prefix + name] = k
    return out


STATE_NAMES = tuple(n for rows in STATES.values() for n in rows)
PARAM_NAMES = tuple(n for rows in PARAMS.values() for n in rows)
_rows = {**_number(STATE_NAMES), **_number(PARAM_NAMES, "P_"), **_number(AUX)}
_codes = {f"{sel}_{kind.upper()}": float(c) for sel, kinds in KINDS.items() for c, kind in enumerate(kinds)}
assert not set(_rows) & set(_codes)
globals().update(_rows)
globals().update(_codes)
NV = len(STATE_NAMES)
NP = len(PARAM_NAMES)
NA = len(AUX)


def code(selector: str, kind: str) -> float:
    """The float stored in row P_<selector> for a kind (ValueError naming the kinds if unknown)."""
    kinds = KINDS[selector]
    if kind not in kinds:
        raise ValueError(f"unknown {selector} kind {kind!r} ({', '.join(kinds)})")
    return float(kinds.index(kind))


def kind(selector: str, value: float) -> str:
    """The kind's name of a selector value."""
    return KINDS[selector][int(value)]
