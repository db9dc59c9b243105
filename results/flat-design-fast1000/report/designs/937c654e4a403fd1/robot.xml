<mujoco model="moghs_robot">
  <compiler angle="radian"/>

  <option timestep="0.00416667" integrator="implicitfast">
    <flag filterparent="disable"/>
  </option>

  <worldbody>
    <geom name="floor" size="5 5 0.1" type="plane" priority="1" friction="0.45 0 0" rgba="0.8 0.8 0.8 1"/>
    <light name="sun" pos="0 0 3"/>
    <frame name="roboGrammar_frame" quat="0.707107 0.707107 0 0">
      <body name="link0" pos="-0.12 0.164225 0" quat="0 0 1 0">
        <inertial pos="0 0 0" mass="0.225" diaginertia="0.00030375 0.00123187 0.00123187"/>
        <joint name="root" type="free"/>
        <geom name="geom0" size="0.045 0.075" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
        <body name="link1" pos="0.075 0 0">
          <inertial pos="0.075 0 0" mass="0.225" diaginertia="0.00030375 0.00123187 0.00123187"/>
          <joint name="joint1" axis="1 0 0" limited="false"/>
          <geom name="geom1" size="0.045 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
          <body name="link2" pos="0.075 0 0" quat="0.707107 0 -0.707107 0">
            <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
            <geom name="geom2" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
            <body name="link4" pos="0.1 0 0">
              <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
              <joint name="joint4" axis="0 1 0" limited="false"/>
              <geom name="geom4" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              <body name="link6" pos="0.15 0 0" quat="0.866025 0 0 -0.5">
                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                <joint name="joint6" limited="false"/>
                <geom name="geom6" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              </body>
            </body>
          </body>
          <body name="link3" pos="0.075 0 0" quat="0.707107 0 0.707107 0">
            <inertial pos="0.05 0 0" mass="0.1" diaginertia="4.16667e-05 0.000208333 0.000208333"/>
            <geom name="geom3" size="0.025 0.05" pos="0.05 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
            <body name="link5" pos="0.1 0 0">
              <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
              <joint name="joint5" axis="0 1 0" limited="false"/>
              <geom name="geom5" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              <body name="link7" pos="0.15 0 0" quat="0.866025 0 0 -0.5">
                <inertial pos="0.075 0 0" mass="0.15" diaginertia="6.25e-05 0.00053125 0.00053125"/>
                <joint name="joint7" axis="0 0 -1" limited="false"/>
                <geom name="geom7" size="0.025 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </frame>
  </worldbody>

  <contact>
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link2" body2="link4"/>
    <exclude body1="link3" body2="link5"/>
    <exclude body1="link4" body2="link6"/>
    <exclude body1="link5" body2="link7"/>
  </contact>
</mujoco>
