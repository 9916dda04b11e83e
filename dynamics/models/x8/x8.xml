<?xml version="1.0"?>
<!--
  Skywalker X8 flying wing for avops, written from published data (no other JSBSim model was used).

  Source: K. Gryte, R. Hann, M. Alam, J. Rohac, T. A. Johansen, T. I. Fossen, "Aerodynamic modeling
  of the Skywalker X8 Fixed-Wing Unmanned Aerial Vehicle", International Conference on Unmanned
  Aircraft Systems (ICUAS), Dallas, 2018, with the parameter set its authors publish with it
  (x8_param.mat of their X8 simulator, github krisgry/x8): the aerodynamic coefficients are the
  paper's (Cn_r = 6 x the XFLR value, Cm_0/Cm_alpha/Cm_de fitted to flight tests, C_Y0 = C_l0 = C_n0 = 0);
  mass and inertia are the authors' rough initial measurements; the thrust model is theirs,
  adapted from Beard and McLain's ("Small Unmanned Aircraft", 2012, ch. 4).

  Mass and geometry: m = 3.364 kg; Jx = 1.229, Jy = 0.1702, Jz = 0.8808, Jxz = 0.9343 kg m2;
  S = 0.75 m2, b = 2.1 m, c = 0.3571 m; propeller disc S_prop = 0.1018 m2, k_motor = 40 m/s, C_prop = 1.
  Forces and moments, all about the centre of gravity, linear in the derivatives given with each
  axis below except the drag: CD = CD0 + CD_a1 alpha + CD_a2 alpha^2 + CD_b1 beta + CD_b2 beta^2 + CD_de de^2.
  Lift and drag act in JSBSim's wind axes, side force and moments in body axes. The X8 has elevons:
  the model's elevator and aileron are their symmetric and antisymmetric parts; it has no rudder.
-->
<fdm_config name="x8" version="2.0" release="ALPHA">

  <fileheader>
    <author>avops</author>
    <description>Skywalker X8 flying wing (Gryte et al. 2018), electric</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.75 </wingarea>
    <wingspan unit="M"> 2.1 </wingspan>
    <chord unit="M"> 0.3571 </chord>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- JSBSim's ixz is the positive integral of xz dm, as the paper's Jxz. -->
    <ixx unit="KG*M2"> 1.229 </ixx>
    <iyy unit="KG*M2"> 0.1702 </iyy>
    <izz unit="KG*M2"> 0.8808 </izz>
    <ixz unit="KG*M2"> 0.9343 </ixz>
    <emptywt unit="KG"> 3.364 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <!-- Skids 0.1 m below the centre of gravity (not from the paper: only so that it can rest on the ground). -->
  <ground_reactions>
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M"> <x> -0.3 </x> <y> 0 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT">
      <location unit="M"> <x> 0.2 </x> <y> -0.5 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT">
      <location unit="M"> <x> 0.2 </x> <y> 0.5 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction> <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1000 </spring_coeff> <damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="x8_motor">
      <thruster file="direct">
        <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      </thruster>
    </engine>
  </propulsion>

  <!-- The published thrust model: with the discharge velocity V_d = Va + throttle (k_motor - Va),
       T = 1/2 rho S_prop C_prop V_d (V_d - Va), along the body x axis through the centre of gravity,
       no propeller torque (k_T_P = 0). SI inside, pounds out. -->
  <external_reactions>
    <force name="propeller" frame="BODY" unit="LBS">
      <function>
        <product>
          <value> 0.2248089 </value>
          <value> 0.5 </value>
          <property>propulsion/x8/rho-kg_m3</property>
          <value> 0.1018 </value>
          <property>propulsion/x8/vd-m_s</property>
          <difference> <property>propulsion/x8/vd-m_s</property> <property>propulsion/x8/va-m_s</property> </difference>
        </product>
      </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <system name="x8-propeller">
    <channel name="discharge velocity">
      <fcs_function name="propulsion/x8/rho-kg_m3">
        <function> <product> <property>atmosphere/rho-slugs_ft3</property> <value> 515.3788 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/x8/va-m_s">
        <function> <product> <property>velocities/vt-fps</property> <value> 0.3048 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/x8/vd-m_s">
        <function>
          <sum>
            <property>propulsion/x8/va-m_s</property>
            <product>
              <property>fcs/throttle-pos-norm[0]</property>
              <difference> <value> 40 </value> <property>propulsion/x8/va-m_s</property> </difference>
            </product>
          </sum>
        </function>
      </fcs_function>
    </channel>
  </system>

  <!-- Deflections in radians with the paper's signs: elevator + trailing edge down (nose down, as
       JSBSim's elevator-cmd-norm), aileron + rolls right. The ranges are avops' choice. The rudder
       command moves nothing (the X8 has none). -->
  <flight_control name="x8">
    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input>fcs/elevator-cmd-norm</input>
        <input>fcs/pitch-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/elevator-control">
        <input>fcs/pitch-trim-sum</input>
        <range> <min> -0.1745 </min> <max> 0.1745 </max> </range>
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
  </flight_control>

  <aerodynamics>
    <axis name="LIFT">
      <function name="aero/force/lift">
        <description>q S (CL0 + CL_alpha alpha + CL_q c/2V q + CL_de de): 0.0867, 4.02, 3.87, 0.278</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <value> 0.0867 </value>
            <product> <value> 4.02 </value> <property>aero/alpha-rad</property> </product>
            <product> <value> 3.87 </value> <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property> </product>
            <product> <value> 0.278 </value> <property>fcs/elevator-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag">
        <description>q S (CD0 + CD_a1 alpha + CD_a2 alpha^2 + CD_b1 beta + CD_b2 beta^2 + CD_de de^2): 0.0197, 0.0791, 1.06, -0.00584, 0.148, 0.0633; CD_q = 0</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <value> 0.0197 </value>
            <product> <value> 0.0791 </value> <property>aero/alpha-rad</property> </product>
            <product> <value> 1.06 </value> <pow> <property>aero/alpha-rad</property> <value> 2 </value> </pow> </product>
            <product> <value> -0.00584 </value> <property>aero/beta-rad</property> </product>
            <product> <value> 0.148 </value> <pow> <property>aero/beta-rad</property> <value> 2 </value> </pow> </product>
            <product> <value> 0.0633 </value> <pow> <property>fcs/elevator-pos-rad</property> <value> 2 </value> </pow> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description>q S (CY_beta beta + CY_p b/2V p + CY_r b/2V r + CY_da da): -0.224, -0.137, 0.0839, 0.0433</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <sum>
            <product> <value> -0.224 </value> <property>aero/beta-rad</property> </product>
            <product> <value> -0.137 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property> </product>
            <product> <value> 0.0839 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property> </product>
            <product> <value> 0.0433 </value> <property>fcs/left-aileron-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description>q S b (Cl_beta beta + Cl_p b/2V p + Cl_r b/2V r + Cl_da da): -0.0849, -0.404, 0.0555, 0.120</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <sum>
            <product> <value> -0.0849 </value> <property>aero/beta-rad</property> </product>
            <product> <value> -0.404 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property> </product>
            <product> <value> 0.0555 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property> </product>
            <product> <value> 0.120 </value> <property>fcs/left-aileron-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description>q S c (Cm0 + Cm_alpha alpha + Cm_q c/2V q + Cm_de de): 0.0227, -0.4629, -1.301, -0.2292</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <sum>
            <value> 0.0227 </value>
            <product> <value> -0.4629 </value> <property>aero/alpha-rad</property> </product>
            <product> <value> -1.301 </value> <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property> </product>
            <product> <value> -0.2292 </value> <property>fcs/elevator-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description>q S b (Cn_beta beta + Cn_p b/2V p + Cn_r b/2V r + Cn_da da): 0.0283, 0.00437, -0.072, -0.00339</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <sum>
            <product> <value> 0.0283 </value> <property>aero/beta-rad</property> </product>
            <product> <value> 0.00437 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property> </product>
            <product> <value> -0.072 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property> </product>
            <product> <value> -0.00339 </value> <property>fcs/left-aileron-pos-rad</property> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
