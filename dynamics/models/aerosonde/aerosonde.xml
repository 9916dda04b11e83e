<?xml version="1.0"?>
<!--
  Aerosonde UAV for avops, written from published data (no other JSBSim model was used).

  Source: R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice", Princeton
  University Press, 2012: the aerodynamic model of chapter 4 with the Aerosonde parameters of the
  book's companion simulation files (mavsim, parameters/aerosonde_parameters.py), which revise
  appendix E (tables E.1/E.2: 13.5 kg, CL_alpha = 3.45, Cm_q = -3.6, ...). avops takes the revision:
  appendix E's lateral control derivatives (Cl_dr = 0.105 > Cl_da = 0.08, Cn_da = 0.06) make the
  rudder roll more than it yaws, and JSBSim's trim, which solves roll with the aileron and yaw with
  the rudder, diverges on them; and appendix E's propulsion (S_prop = 0.2027 m2, k_motor = 80) gives
  an unphysical 820 N of static thrust.

  Mass and geometry: m = 11.0 kg; Jx = 0.8244, Jy = 1.135, Jz = 1.759, Jxz = 0.1204 kg m2;
  S = 0.55 m2, b = 2.8956 m, c = 0.18994 m, e = 0.9 (AR = b^2 / S = 15.245).
  Lift by eq. 4.9 (CL0 + CLa alpha blended into a flat plate 2 sign(a) sin^2(a) cos(a) by the sigmoid
  of eq. 4.10, M = 50, alpha0 = 0.47 rad); drag by eq. 4.11 (CDp + (CL0 + CLa alpha)^2 / (pi e AR),
  CDp = 0.043); every other term linear in the derivatives given with each axis below. Lift and drag
  act in JSBSim's wind axes, side force and moments in body axes, all about the centre of gravity
  (the book's reference point).

  Propulsion: McLain's motor and propeller model (the book's supplement to chapter 4, "propeller
  thrust and torque", same parameter file): brushless DC motor KV = 145 rpm/V, R = 0.042 ohm,
  i0 = 1.5 A, 12 cells (V_max = 44.4 V, throttle = voltage fraction); 20 in propeller with
  C_T(J) = 0.09357 - 0.06044 J - 0.1079 J^2, C_Q(J) = 0.005230 + 0.004970 J - 0.01664 J^2. The thrust
  is that model's steady state, computed in this file (external_reactions below), with no
  propeller torque (as the book's forces and moments).
-->
<fdm_config name="aerosonde" version="2.0" release="ALPHA">

  <fileheader>
    <author>avops</author>
    <description>Aerosonde UAV (Beard and McLain 2012, revised parameters), electric</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.55 </wingarea>
    <wingspan unit="M"> 2.8956 </wingspan>
    <chord unit="M"> 0.18994 </chord>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- JSBSim's ixz is the positive integral of xz dm, as the book's Jxz. -->
    <ixx unit="KG*M2"> 0.8244 </ixx>
    <iyy unit="KG*M2"> 1.135 </iyy>
    <izz unit="KG*M2"> 1.759 </izz>
    <ixz unit="KG*M2"> 0.1204 </ixz>
    <emptywt unit="KG"> 11.0 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <!-- Skids 0.25 m below the centre of gravity (not from the book: only so that it can rest on the ground). -->
  <ground_reactions>
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M"> <x> -0.5 </x> <y> 0 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT">
      <location unit="M"> <x> 0.2 </x> <y> -0.4 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT">
      <location unit="M"> <x> 0.2 </x> <y> 0.4 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="aerosonde_motor">
      <thruster file="direct">
        <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      </thruster>
    </engine>
  </propulsion>

  <!-- McLain's propeller model in its steady state (the book's: no propeller inertia, no torque):
       with the motor voltage V_in = 44.4 V x throttle, the propeller speed Omega solves the motor's
       torque balance a Omega^2 + b Omega + c = 0,
         a = rho D^5 C_Q0 / (2 pi)^2, b = rho D^4 C_Q1 Va / (2 pi) + KQ^2 / R,
         c = rho D^3 C_Q2 Va^2 - KQ V_in / R + KQ i0,
       and the thrust is T = rho D^4 C_T0 Omega^2 / (2 pi)^2 + rho D^3 C_T1 Va Omega / (2 pi) + rho D^2 C_T2 Va^2,
       along the body x axis through the centre of gravity. D = 0.508 m, KQ = KV = 60 / (2 pi 145)
       = 0.065856 V s/rad, R = 0.042 ohm, i0 = 1.5 A. SI inside, pounds out. -->
  <external_reactions>
    <force name="propeller" frame="BODY" unit="LBS">
      <function>
        <product>
          <value> 0.2248089 </value>
          <property>propulsion/aerosonde/rho-kg_m3</property>
          <sum>
            <!-- D^4 C_T0 / (2 pi)^2 = 0.066597 x 0.09357 / 39.478 -->
            <product> <value> 1.57845e-4 </value> <pow> <property>propulsion/aerosonde/omega-rad_s</property> <value> 2 </value> </pow> </product>
            <!-- D^3 C_T1 / (2 pi) = 0.131097 x -0.06044 / 6.28319 -->
            <product> <value> -1.26106e-3 </value> <property>propulsion/aerosonde/va-m_s</property> <property>propulsion/aerosonde/omega-rad_s</property> </product>
            <!-- D^2 C_T2 = 0.258064 x -0.1079 -->
            <product> <value> -2.78451e-2 </value> <pow> <property>propulsion/aerosonde/va-m_s</property> <value> 2 </value> </pow> </product>
          </sum>
        </product>
      </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <system name="aerosonde-propeller">
    <channel name="propeller speed">
      <fcs_function name="propulsion/aerosonde/rho-kg_m3">
        <function> <product> <property>atmosphere/rho-slugs_ft3</property> <value> 515.3788 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/aerosonde/va-m_s">
        <function> <product> <property>velocities/vt-fps</property> <value> 0.3048 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/aerosonde/a">
        <!-- rho D^5 C_Q0 / (2 pi)^2 = rho x 0.0338208 x 0.005230 / 39.478 -->
        <function> <product> <property>propulsion/aerosonde/rho-kg_m3</property> <value> 4.48188e-6 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/aerosonde/b">
        <!-- rho D^4 C_Q1 Va / (2 pi) + KQ^2 / R = rho Va 0.066597 x 0.004970 / 6.28319 + 0.103266 -->
        <function>
          <sum>
            <product> <property>propulsion/aerosonde/rho-kg_m3</property> <property>propulsion/aerosonde/va-m_s</property> <value> 5.26783e-5 </value> </product>
            <value> 0.103266 </value>
          </sum>
        </function>
      </fcs_function>
      <fcs_function name="propulsion/aerosonde/c">
        <!-- rho D^3 C_Q2 Va^2 - KQ V_in / R + KQ i0 = rho Va^2 x 0.131097 x -0.01664 - 1.568028 x 44.4 throttle + 0.098786 -->
        <function>
          <sum>
            <product> <property>propulsion/aerosonde/rho-kg_m3</property> <pow> <property>propulsion/aerosonde/va-m_s</property> <value> 2 </value> </pow> <value> -2.18145e-3 </value> </product>
            <product> <value> -69.6205 </value> <property>fcs/throttle-pos-norm[0]</property> </product>
            <value> 0.098786 </value>
          </sum>
        </function>
      </fcs_function>
      <fcs_function name="propulsion/aerosonde/omega-rad_s">
        <function>
          <quotient>
            <difference>
              <sqrt>
                <max>
                  <value> 0 </value>
                  <difference>
                    <pow> <property>propulsion/aerosonde/b</property> <value> 2 </value> </pow>
                    <product> <value> 4 </value> <property>propulsion/aerosonde/a</property> <property>propulsion/aerosonde/c</property> </product>
                  </difference>
                </max>
              </sqrt>
              <property>propulsion/aerosonde/b</property>
            </difference>
            <product> <value> 2 </value> <property>propulsion/aerosonde/a</property> </product>
          </quotient>
        </function>
      </fcs_function>
    </channel>
  </system>

  <!-- Deflections in radians with the book's signs: elevator + trailing edge down (nose down, as
       JSBSim's elevator-cmd-norm), aileron + rolls right, rudder + yaws left (Cn_dr < 0). The
       ranges are avops' choice (the book gives none). -->
  <flight_control name="aerosonde">
    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input>fcs/elevator-cmd-norm</input>
        <input>fcs/pitch-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/elevator-control">
        <input>fcs/pitch-trim-sum</input>
        <range> <min> -0.5236 </min> <max> 0.5236 </max> </range>
        <output>fcs/elevator-pos-rad</output>
      </aerosurface_scale>
    </channel>
    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input>fcs/aileron-cmd-norm</input>
        <input>fcs/roll-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/aileron-control">
        <input>fcs/roll-trim-sum</input>
        <range> <min> -0.1745 </min> <max> 0.1745 </max> </range>
        <output>fcs/left-aileron-pos-rad</output>
      </aerosurface_scale>
    </channel>
    <channel name="Yaw">
      <summer name="fcs/rudder-command-sum">
        <input>fcs/rudder-cmd-norm</input>
        <input>fcs/yaw-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/rudder-control">
        <input>fcs/rudder-command-sum</input>
        <range> <min> -0.3491 </min> <max> 0.3491 </max> </range>
        <output>fcs/rudder-pos-rad</output>
      </aerosurface_scale>
    </channel>
  </flight_control>

  <aerodynamics>
    <!-- Book eq. 4.10: sigma(alpha) = (1 + e^-M(a-a0) + e^M(a+a0)) / ((1 + e^-M(a-a0)) (1 + e^M(a+a0))). -->
    <function name="aero/function/stall-blend">
      <description>Sigmoid blending the linear lift into the flat plate (M = 50, alpha0 = 0.47 rad)</description>
      <quotient>
        <sum>
          <value> 1 </value>
          <exp> <product> <value> -50 </value> <difference> <property>aero/alpha-rad</property> <value> 0.47 </value> </difference> </product> </exp>
          <exp> <product> <value> 50 </value> <sum> <property>aero/alpha-rad</property> <value> 0.47 </value> </sum> </product> </exp>
        </sum>
        <product>
          <sum> <value> 1 </value> <exp> <product> <value> -50 </value> <difference> <property>aero/alpha-rad</property> <value> 0.47 </value> </difference> </product> </exp> </sum>
          <sum> <value> 1 </value> <exp> <product> <value> 50 </value> <sum> <property>aero/alpha-rad</property> <value> 0.47 </value> </sum> </product> </exp> </sum>
        </product>
      </quotient>
    </function>
    <function name="aero/function/CL-linear">
      <description>CL0 + CLalpha alpha = 0.23 + 5.61 alpha</description>
      <sum> <value> 0.23 </value> <product> <value> 5.61 </value> <property>aero/alpha-rad</property> </product> </sum>
    </function>
    <function name="aero/function/CL-alpha">
      <description>Book eq. 4.9: (1 - sigma) (CL0 + CLa alpha) + sigma 2 sign(alpha) sin^2(alpha) cos(alpha)</description>
      <sum>
        <product>
          <difference> <value> 1 </value> <property>aero/function/stall-blend</property> </difference>
          <property>aero/function/CL-linear</property>
        </product>
        <product>
          <property>aero/function/stall-blend</property>
          <value> 2 </value>
          <sign> <property>aero/alpha-rad</property> </sign>
          <pow> <sin> <property>aero/alpha-rad</property> </sin> <value> 2 </value> </pow>
          <cos> <property>aero/alpha-rad</property> </cos>
        </product>
      </sum>
    </function>

    <axis name="LIFT">
      <function name="aero/force/lift">
        <description>q S (CL(alpha) + CL_q c/2V q + CL_de de): CL_q = 7.95, CL_de = 0.13</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <property>aero/function/CL-alpha</property>
            <product> <value> 7.95 </value> <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property> </product>
            <product> <value> 0.13 </value> <property>fcs/elevator-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag">
        <description>Book eq. 4.11: q S (CDp + (CL0 + CLa alpha)^2 / (pi e AR) + CD_de de): CDp = 0.043, pi e AR = 43.103, CD_q = 0, CD_de = 0.0135</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <value> 0.043 </value>
            <product> <value> 0.0135 </value> <property>fcs/elevator-pos-rad</property> </product>
            <quotient>
              <pow> <property>aero/function/CL-linear</property> <value> 2 </value> </pow>
              <value> 43.103 </value>
            </quotient>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description>q S (CY_beta beta + CY_da da + CY_dr dr): -0.98, 0.075, 0.19; CY_p = CY_r = 0</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <product> <value> -0.98 </value> <property>aero/beta-rad</property> </product>
            <product> <value> 0.075 </value> <property>fcs/left-aileron-pos-rad</property> </product>
            <product> <value> 0.19 </value> <property>fcs/rudder-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description>q S b (Cl_beta beta + Cl_p b/2V p + Cl_r b/2V r + Cl_da da + Cl_dr dr): -0.13, -0.51, 0.25, 0.17, 0.0024</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <sum>
            <product> <value> -0.13 </value> <property>aero/beta-rad</property> </product>
            <product> <value> -0.51 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property> </product>
            <product> <value> 0.25 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property> </product>
            <product> <value> 0.17 </value> <property>fcs/left-aileron-pos-rad</property> </product>
            <product> <value> 0.0024 </value> <property>fcs/rudder-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description>q S c (Cm0 + Cm_alpha alpha + Cm_q c/2V q + Cm_de de): 0.0135, -2.74, -38.21, -0.99</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <sum>
            <value> 0.0135 </value>
            <product> <value> -2.74 </value> <property>aero/alpha-rad</property> </product>
            <product> <value> -38.21 </value> <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property> </product>
            <product> <value> -0.99 </value> <property>fcs/elevator-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description>q S b (Cn_beta beta + Cn_p b/2V p + Cn_r b/2V r + Cn_da da + Cn_dr dr): 0.073, 0.069, -0.095, -0.011, -0.069</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <sum>
            <product> <value> 0.073 </value> <property>aero/beta-rad</property> </product>
            <product> <value> 0.069 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property> </product>
            <product> <value> -0.095 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property> </product>
            <product> <value> -0.011 </value> <property>fcs/left-aileron-pos-rad</property> </product>
            <product> <value> -0.069 </value> <property>fcs/rudder-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
