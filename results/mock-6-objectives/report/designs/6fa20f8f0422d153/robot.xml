<mujoco model="moghs_robot">
  <compiler angle="radian"/>

  <option timestep="0.00416667" integrator="implicitfast">
    <flag filterparent="disable"/>
  </option>

  <worldbody>
    <geom name="floor" size="5 5 0.1" type="plane" priority="1" friction="0.45 0 0" rgba="0.8 0.8 0.8 1"/>
    <light name="sun" pos="0 0 3"/>
    <frame name="roboGrammar_frame" quat="0.707107 0.707107 0 0">
      <body name="link0" pos="-0.12 0.424032 0" quat="0 0 1 0">
        <inertial pos="0 0 0" mass="0.45" diaginertia="0.0006075 0.00246375 0.00246375"/>
        <joint name="root" type="free"/>
        <geom name="geom0" size="0.045 0.075" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
        <body name="link1" quat="0.707107 0 -0.707107 0">
          <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
          <geom name="geom1" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
          <body name="link3" pos="0.1 0 0" quat="0.707107 0 0.707107 0">
            <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
            <joint name="joint3" axis="1 0 0" limited="false"/>
            <geom name="geom3" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
            <body name="link5" pos="0.15 0 0">
              <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
              <joint name="joint5" axis="0 1 0" limited="false"/>
              <geom name="geom5" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              <body name="link7" pos="0.1 0 0" quat="0.866025 0 0 -0.5">
                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                <joint name="joint7" limited="false"/>
                <geom name="geom7" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                <body name="link9" pos="0.15 0 0" quat="0.866025 0 0 0.5">
                  <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                  <joint name="joint9" limited="false"/>
                  <geom name="geom9" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                  <body name="link11" pos="0.15 0 0">
                    <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                    <joint name="joint11" axis="0 1 0" limited="false"/>
                    <geom name="geom11" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                    <body name="link13" pos="0.15 0 0" quat="0.707107 0 -0.707107 0">
                      <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                      <joint name="joint13" axis="1 0 0" limited="false"/>
                      <geom name="geom13" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                      <body name="link15" pos="0.15 0 0" quat="0.707107 0 0.707107 0">
                        <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                        <joint name="joint15" axis="1 0 0" limited="false"/>
                        <geom name="geom15" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                        <body name="link17" pos="0.15 0 0">
                          <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                          <joint name="joint17" axis="0 1 0" limited="false"/>
                          <geom name="geom17" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                          <body name="link19" pos="0.15 0 0" quat="0.707107 0 -0.707107 0">
                            <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                            <joint name="joint19" axis="1 0 0" limited="false"/>
                            <geom name="geom19" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                            <body name="link21" pos="0.15 0 0" quat="0.866025 0 0 -0.5">
                              <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                              <joint name="joint21" limited="false"/>
                              <geom name="geom21" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                              <body name="link23" pos="0.15 0 0" quat="0.707107 0 0.707107 0">
                                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                                <joint name="joint23" axis="1 0 0" limited="false"/>
                                <geom name="geom23" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                                <body name="link25" pos="0.15 0 0" quat="0.707107 0 -0.707107 0">
                                  <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                                  <joint name="joint25" axis="1 0 0" limited="false"/>
                                  <geom name="geom25" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                                </body>
                              </body>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
        <body name="link2" quat="0.707107 0 0.707107 0">
          <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
          <geom name="geom2" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
          <body name="link4" pos="0.1 0 0" quat="0.707107 0 -0.707107 0">
            <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
            <joint name="joint4" axis="1 0 0" limited="false"/>
            <geom name="geom4" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
            <body name="link6" pos="0.15 0 0">
              <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
              <joint name="joint6" axis="0 1 0" limited="false"/>
              <geom name="geom6" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              <body name="link8" pos="0.1 0 0" quat="0.866025 0 0 -0.5">
                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                <joint name="joint8" axis="0 0 -1" limited="false"/>
                <geom name="geom8" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                <body name="link10" pos="0.15 0 0" quat="0.866025 0 0 0.5">
                  <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                  <joint name="joint10" axis="0 0 -1" limited="false"/>
                  <geom name="geom10" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                  <body name="link12" pos="0.15 0 0">
                    <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                    <joint name="joint12" axis="0 1 0" limited="false"/>
                    <geom name="geom12" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                    <body name="link14" pos="0.15 0 0" quat="0.707107 0 0.707107 0">
                      <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                      <joint name="joint14" axis="1 0 0" limited="false"/>
                      <geom name="geom14" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                      <body name="link16" pos="0.15 0 0" quat="0.707107 0 -0.707107 0">
                        <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                        <joint name="joint16" axis="1 0 0" limited="false"/>
                        <geom name="geom16" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                        <body name="link18" pos="0.15 0 0">
                          <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                          <joint name="joint18" axis="0 1 0" limited="false"/>
                          <geom name="geom18" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                          <body name="link20" pos="0.15 0 0" quat="0.707107 0 0.707107 0">
                            <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                            <joint name="joint20" axis="1 0 0" limited="false"/>
                            <geom name="geom20" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                            <body name="link22" pos="0.15 0 0" quat="0.866025 0 0 -0.5">
                              <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                              <joint name="joint22" axis="0 0 -1" limited="false"/>
                              <geom name="geom22" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                              <body name="link24" pos="0.15 0 0" quat="0.707107 0 -0.707107 0">
                                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                                <joint name="joint24" axis="1 0 0" limited="false"/>
                                <geom name="geom24" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                                <body name="link26" pos="0.15 0 0" quat="0.707107 0 0.707107 0">
                                  <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                                  <joint name="joint26" axis="1 0 0" limited="false"/>
                                  <geom name="geom26" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
                                </body>
                              </body>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </frame>
  </worldbody>

  <contact>
    <exclude body1="link1" body2="link3"/>
    <exclude body1="link2" body2="link4"/>
    <exclude body1="link3" body2="link5"/>
    <exclude body1="link4" body2="link6"/>
    <exclude body1="link5" body2="link7"/>
    <exclude body1="link6" body2="link8"/>
    <exclude body1="link7" body2="link9"/>
    <exclude body1="link8" body2="link10"/>
    <exclude body1="link9" body2="link11"/>
    <exclude body1="link10" body2="link12"/>
    <exclude body1="link11" body2="link13"/>
    <exclude body1="link12" body2="link14"/>
    <exclude body1="link13" body2="link15"/>
    <exclude body1="link14" body2="link16"/>
    <exclude body1="link15" body2="link17"/>
    <exclude body1="link16" body2="link18"/>
    <exclude body1="link17" body2="link19"/>
    <exclude body1="link18" body2="link20"/>
    <exclude body1="link19" body2="link21"/>
    <exclude body1="link20" body2="link22"/>
    <exclude body1="link21" body2="link23"/>
    <exclude body1="link22" body2="link24"/>
    <exclude body1="link23" body2="link25"/>
    <exclude body1="link24" body2="link26"/>
  </contact>
</mujoco>
