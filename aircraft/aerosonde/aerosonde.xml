<?xml version="1.0"?>
<!--
  Aerosonde-class small UAV for formation_bridge (JSBSim 6-DOF twin).

  Written from scratch for this project (MIT, like the rest of formation_bridge); no XML was
  copied from any other JSBSim/FlightGear model. Every figure comes from:

    R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice",
    Princeton University Press, 2012, Appendix E (Table E.2, "Aerosonde UAV") and the
    force/moment model of chapter 4 (eqs. 4.6-4.19: linear coefficients, the sigmoid stall
    blend sigma(alpha) of eq. 4.10, the quadratic drag polar of eq. 4.11).

  Published figures used (SI):
    mass m = 13.5 kg; Jx = 0.8244, Jy = 1.135, Jz = 1.759, Jxz = 0.1204 kg m^2
    S = 0.55 m^2, b = 2.8956 m, c = 0.18994 m, e = 0.9
    CL0 = 0.28, CL_alpha = 3.45, CL_q = 0, CL_de = -0.36
    CD_p = 0.0437 (parasitic, used in the polar), CD_q = 0, CD_de = 0
    Cm0 = -0.02338, Cm_alpha = -0.38, Cm_q = -3.6, Cm_de = -0.5
    M = 50, alpha0 = 0.4712 rad (stall blend)
    CY0 = 0, CY_beta = -0.98, CY_p = 0, CY_r = 0, CY_da = 0, CY_dr = -0.17
    Cl0 = 0, Cl_beta = -0.12, Cl_p = -0.26, Cl_r = 0.14, Cl_da = 0.08, Cl_dr = 0.105
    Cn0 = 0, Cn_beta = 0.25, Cn_p = 0.022, Cn_r = -0.35, Cn_da = 0.06, Cn_dr = -0.032
    S_prop = 0.2027 m^2 (prop disc), k_Tp = 0 (no motor torque)

  Deviations from the book (see docs/airframe.md):
    * Thrust. The book's momentum model T = 1/2 rho S_prop C_prop ((k_motor dt)^2 - V^2)
      with C_prop = 1, k_motor = 80 m/s gives 822 N static thrust (6 x the weight). We keep
      its form - thrust falls with the square of airspeed, like a fixed-pitch propeller's -
      but make it linear in throttle and fit two figures:
        T = dt * 1/2 rho S_prop C_prop (k_motor^2 - V^2), clipped at >= 0,
        k_motor = 45 m/s (zero-thrust airspeed), C_prop = 0.24 (static thrust 60 N, T/W 0.45).
      It is an external force along body x through the CG, so nothing spins up at reset.
    * Surface limits (not in the book): aileron +-20 deg, elevator +-25 deg, rudder +-30 deg.
    * Landing-gear contact points (not in the book) so ground contact is detectable.

  Sign conventions (JSBSim's):
    fcs/aileron-cmd-norm  + : rolls right   (Cl_da > 0)
    fcs/elevator-cmd-norm + : nose down     (Cm_de < 0; trailing edge down)
    fcs/rudder-cmd-norm   + : nose left     (Cn_dr < 0; trailing edge left)
    fcs/throttle-cmd-norm in [0, 1]
  Structural frame: x aft, y right, z up, metres, origin at the CG (= aero reference point,
  because the book's coefficients are about the CG).
-->
<fdm_config name="aerosonde" version="2.0" release="ALPHA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author>formation_bridge</author>
    <filecreationdate>2024-01-01</filecreationdate>
    <version>1.0</version>
    <description>Aerosonde UAV after Beard and McLain (2012), Appendix E</description>
    <reference refID="BM2012" author="R. W. Beard, T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, Appendix E" date="2012"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.55 </wingarea>
    <wingspan unit="M"> 2.8956 </wingspan>
    <chord unit="M"> 0.18994 </chord>
    <htailarea unit="M2"> 0.0 </htailarea>
    <htailarm unit="M"> 0.0 </htailarm>
    <vtailarea unit="M2"> 0.0 </vtailarea>
    <vtailarm unit="M"> 0.0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> -0.5 </x> <y> 0.0 </y> <z> 0.05 </z> </location>
    <location name="VRP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.8244 </ixx>
    <iyy unit="KG*M2"> 1.135 </iyy>
    <izz unit="KG*M2"> 1.759 </izz>
    <ixz unit="KG*M2"> 0.1204 </ixz>
    <emptywt unit="KG"> 13.5 </emptywt>
    <location name="CG" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <!-- Tricycle gear 0.25 m below the CG, plus wing-tip and tail structure points. -->
    <contact type="BOGEY" name="NOSE">
      <location unit="M"> <x> -0.45 </x> <y> 0.0 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="M"> <x> 0.08 </x> <y> -0.3 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="M"> <x> 0.08 </x> <y> 0.3 </y> <z> -0.25 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="STRUCTURE" name="LEFT_WING_TIP">
      <location unit="M"> <x> 0.05 </x> <y> -1.4478 </y> <z> 0.0 </z> </location>
      <static_friction> 1 </static_friction>
      <dynamic_friction> 1 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_WING_TIP">
      <location unit="M"> <x> 0.05 </x> <y> 1.4478 </y> <z> 0.0 </z> </location>
      <static_friction> 1 </static_friction>
      <dynamic_friction> 1 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TAIL">
      <location unit="M"> <x> 1.3 </x> <y> 0.0 </y> <z> -0.05 </z> </location>
      <static_friction> 1 </static_friction>
      <dynamic_friction> 1 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <external_reactions>
    <property>fcs/throttle-pos-norm</property>
    <!-- Thrust (lbf) = dt * 1/2 rho S_prop C_prop (k_motor^2 - V^2), >= 0.
         rho slug/ft^3, S_prop = 0.2027 m^2 = 2.18182 ft^2, C_prop = 0.24,
         k_motor = 45 m/s = 147.638 ft/s (so k_motor^2 = 21797.0 ft^2/s^2). -->
    <force name="thrust" frame="BODY">
      <function>
        <description>Propeller thrust, lbf (adapted Beard and McLain eq. 4.19)</description>
        <max>
          <value> 0.0 </value>
          <product>
            <property>fcs/throttle-pos-norm</property>
            <value> 0.5 </value>
            <property>atmosphere/rho-slugs_ft3</property>
            <value> 2.18182 </value>
            <value> 0.24 </value>
            <difference>
              <value> 21797.0 </value>
              <pow>
                <property>velocities/vt-fps</property>
                <value> 2.0 </value>
              </pow>
            </difference>
          </product>
        </max>
      </function>
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <direction> <x> 1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </direction>
    </force>
  </external_reactions>

  <flight_control name="FCS">
    <!-- No JSBSim engine, so the throttle command is declared here. -->
    <property value="0.0">fcs/throttle-cmd-norm</property>
    <channel name="Pitch">
      <pure_gain name="fcs/elevator-pos-rad">
        <input>fcs/elevator-cmd-norm</input>
        <gain> 0.436332 </gain>
        <clipto> <min> -0.436332 </min> <max> 0.436332 </max> </clipto>
        <output>fcs/elevator-pos-rad</output>
      </pure_gain>
    </channel>
    <channel name="Roll">
      <pure_gain name="fcs/aileron-pos-rad">
        <input>fcs/aileron-cmd-norm</input>
        <gain> 0.349066 </gain>
        <clipto> <min> -0.349066 </min> <max> 0.349066 </max> </clipto>
        <output>fcs/aileron-pos-rad</output>
      </pure_gain>
    </channel>
    <channel name="Yaw">
      <pure_gain name="fcs/rudder-pos-rad">
        <input>fcs/rudder-cmd-norm</input>
        <gain> 0.523599 </gain>
        <clipto> <min> -0.523599 </min> <max> 0.523599 </max> </clipto>
        <output>fcs/rudder-pos-rad</output>
      </pure_gain>
    </channel>
    <channel name="Throttle">
      <pure_gain name="fcs/throttle-pos-norm">
        <input>fcs/throttle-cmd-norm</input>
        <gain> 1.0 </gain>
        <clipto> <min> 0.0 </min> <max> 1.0 </max> </clipto>
        <output>fcs/throttle-pos-norm</output>
      </pure_gain>
    </channel>
  </flight_control>

  <aerodynamics>
    <!-- B&M eq. 4.10: sigma(alpha) = (1 + e^-M(a-a0) + e^M(a+a0)) / ((1 + e^-M(a-a0))(1 + e^M(a+a0))),
         M = 50, a0 = 0.4712 rad. 0 in the linear range, 1 past stall. -->
    <function name="aero/stall-sigma">
      <description>Stall blending function sigma(alpha), dimensionless</description>
      <quotient>
        <sum>
          <value> 1.0 </value>
          <exp> <product> <value> -50.0 </value>
            <difference> <property>aero/alpha-rad</property> <value> 0.4712 </value> </difference>
          </product> </exp>
          <exp> <product> <value> 50.0 </value>
            <sum> <property>aero/alpha-rad</property> <value> 0.4712 </value> </sum>
          </product> </exp>
        </sum>
        <product>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> -50.0 </value>
              <difference> <property>aero/alpha-rad</property> <value> 0.4712 </value> </difference>
            </product> </exp>
          </sum>
          <sum>
            <value> 1.0 </value>
            <exp> <product> <value> 50.0 </value>
              <sum> <property>aero/alpha-rad</property> <value> 0.4712 </value> </sum>
            </product> </exp>
          </sum>
        </product>
      </quotient>
    </function>

    <!-- CL_lin = CL0 + CL_alpha alpha (the attached-flow lift) -->
    <function name="aero/cl-linear">
      <description>Attached-flow lift coefficient CL0 + CL_alpha*alpha</description>
      <sum>
        <value> 0.28 </value>
        <product> <value> 3.45 </value> <property>aero/alpha-rad</property> </product>
      </sum>
    </function>

    <!-- CL(alpha) = (1 - sigma) CL_lin + sigma * 2 sign(a) sin^2(a) cos(a)  (B&M eq. 4.9) -->
    <function name="aero/cl-alpha-blend">
      <description>Lift coefficient vs alpha with stall blend</description>
      <sum>
        <product>
          <difference> <value> 1.0 </value> <property>aero/stall-sigma</property> </difference>
          <property>aero/cl-linear</property>
        </product>
        <product>
          <property>aero/stall-sigma</property>
          <value> 2.0 </value>
          <sin> <property>aero/alpha-rad</property> </sin>
          <abs> <sin> <property>aero/alpha-rad</property> </sin> </abs>
          <cos> <property>aero/alpha-rad</property> </cos>
        </product>
      </sum>
    </function>

    <axis name="LIFT">
      <function name="aero/force/Lift_alpha">
        <description>Lift from alpha (stall-blended), lbf</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/cl-alpha-blend</property>
        </product>
      </function>
      <function name="aero/force/Lift_elevator">
        <description>Lift from elevator, CL_de = -0.36 /rad (as published)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value> -0.36 </value>
          <property>fcs/elevator-pos-rad</property>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <!-- B&M eq. 4.11: CD(alpha) = CD_p + (CL0 + CL_alpha alpha)^2 / (pi e AR),
           AR = b^2/S = 15.245, pi e AR = 43.103 -->
      <function name="aero/force/Drag_polar">
        <description>Drag polar, lbf</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <sum>
            <value> 0.0437 </value>
            <quotient>
              <pow> <property>aero/cl-linear</property> <value> 2.0 </value> </pow>
              <value> 43.103 </value>
            </quotient>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/Side_beta">
        <description>Side force from sideslip, CY_beta = -0.98</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <value> -0.98 </value> <property>aero/beta-rad</property>
        </product>
      </function>
      <function name="aero/force/Side_rudder">
        <description>Side force from rudder, CY_dr = -0.17</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <value> -0.17 </value> <property>fcs/rudder-pos-rad</property>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/Roll_beta">
        <description>Cl_beta = -0.12</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> -0.12 </value> <property>aero/beta-rad</property>
        </product>
      </function>
      <function name="aero/moment/Roll_damp">
        <description>Cl_p = -0.26 (p b / 2V)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> -0.26 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property>
        </product>
      </function>
      <function name="aero/moment/Roll_yaw">
        <description>Cl_r = 0.14 (r b / 2V)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.14 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property>
        </product>
      </function>
      <function name="aero/moment/Roll_aileron">
        <description>Cl_da = 0.08</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.08 </value> <property>fcs/aileron-pos-rad</property>
        </product>
      </function>
      <function name="aero/moment/Roll_rudder">
        <description>Cl_dr = 0.105 (as published)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.105 </value> <property>fcs/rudder-pos-rad</property>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/Pitch_basic">
        <description>Cm0 + Cm_alpha alpha = -0.02338 - 0.38 alpha</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <sum>
            <value> -0.02338 </value>
            <product> <value> -0.38 </value> <property>aero/alpha-rad</property> </product>
          </sum>
        </product>
      </function>
      <function name="aero/moment/Pitch_damp">
        <description>Cm_q = -3.6 (q c / 2V)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <value> -3.6 </value> <property>aero/ci2vel</property> <property>velocities/q-aero-rad_sec</property>
        </product>
      </function>
      <function name="aero/moment/Pitch_elevator">
        <description>Cm_de = -0.5</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/cbarw-ft</property>
          <value> -0.5 </value> <property>fcs/elevator-pos-rad</property>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/Yaw_beta">
        <description>Cn_beta = 0.25</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.25 </value> <property>aero/beta-rad</property>
        </product>
      </function>
      <function name="aero/moment/Yaw_roll">
        <description>Cn_p = 0.022 (p b / 2V)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.022 </value> <property>aero/bi2vel</property> <property>velocities/p-aero-rad_sec</property>
        </product>
      </function>
      <function name="aero/moment/Yaw_damp">
        <description>Cn_r = -0.35 (r b / 2V)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> -0.35 </value> <property>aero/bi2vel</property> <property>velocities/r-aero-rad_sec</property>
        </product>
      </function>
      <function name="aero/moment/Yaw_aileron">
        <description>Cn_da = 0.06 (as published)</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> 0.06 </value> <property>fcs/aileron-pos-rad</property>
        </product>
      </function>
      <function name="aero/moment/Yaw_rudder">
        <description>Cn_dr = -0.032</description>
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property> <property>metrics/bw-ft</property>
          <value> -0.032 </value> <property>fcs/rudder-pos-rad</property>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
