<!-- ANYmal C, converted by grove_rl/envs/convert_anymal.py from ANYbotics' URDF (BSD-3-Clause, see ANYmal_c_license.txt next to this file). -->
<mujoco model="anymal_c">
  <compiler angle="radian" />
  <option timestep="0.005" impratio="10" cone="elliptic" />
  <worldbody>
    <geom name="floor" size="50 50 0.1" type="plane" rgba="0.35 0.45 0.55 1" />
    <light name="key" castshadow="false" pos="0 0 4" type="directional" />
    <body name="base">
      <inertial pos="-0.0177939 -0.00017817 0.00850434" quat="-0.00372392 0.719574 -0.00764624 0.694363" mass="26.3732" diaginertia="1.8379 1.78413 0.213543" />
      <joint name="root" type="free" />
      <geom size="0.1 0.375" quat="0.707107 0 0.707107 0" type="cylinder" />
      <frame pos="0.2999 0.104 0" quat="0.258819 0.965926 0 0">
        <body name="LF_HIP" quat="1 0 0 0">
          <inertial pos="0.0566606 -0.015294 -0.00829784" quat="-0.127978 0.709783 -0.135278 0.679359" mass="2.781" diaginertia="0.00585729 0.00491868 0.00329081" />
          <joint name="LF_HAA" range="-0.7 0.7" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
          <frame quat="0.258819 -0.965926 0 0">
            <frame pos="0.0599 0.08381 0" quat="0.707107 0 0 0.707107">
              <body name="LF_THIGH">
                <inertial pos="0.0308147 4.64995e-05 -0.245696" quat="0.993166 -0.00515244 -0.0806591 0.0841973" mass="3.071" diaginertia="0.03025 0.0298943 0.00418465" />
                <joint name="LF_HFE" range="-1.6 1.6" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
                <frame quat="0.707107 0 0 -0.707107">
                  <frame pos="0 0.1003 -0.285" quat="0.707107 0 0 0.707107">
                    <geom size="0.06 0.04" pos="-0.07 0 0" quat="0.707107 0 0.707107 0" type="cylinder" />
                    <body name="LF_SHANK">
                      <inertial pos="0.005462 -0.0612528 -0.0806598" quat="0.992934 -0.115904 -0.00105487 -0.0254421" mass="0.58842" diaginertia="0.0101637 0.00923838 0.00111927" />
                      <joint name="LF_KFE" range="-2.6 0" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
                      <geom size="0.0175 0.1" pos="0.01 -0.1 -0.2" type="cylinder" />
                      <body name="LF_FOOT" pos="0.01305 -0.08795 -0.31547">
                        <geom name="LF_foot" size="0.03" rgba="0.1 0.1 0.1 1" />
                      </body>
                    </body>
                  </frame>
                </frame>
                <geom name="LF_thigh_visual" size="0.04 0.151067" pos="0.05015 0 -0.1425" quat="0.98572 0 -0.16839 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.8 0.3 0.1 1" />
              </body>
            </frame>
          </frame>
        </body>
      </frame>
      <frame pos="0.2999 -0.104 0" quat="0.258819 -0.965926 0 0">
        <body name="RF_HIP" quat="1 0 0 0">
          <inertial pos="0.0567633 0.015294 -0.00829784" quat="0.13524 0.679072 0.127985 0.710065" mass="2.781" diaginertia="0.00585928 0.0049205 0.00329064" />
          <joint name="RF_HAA" range="-0.7 0.7" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
          <frame quat="0.258819 0.965926 0 0">
            <frame pos="0.0599 -0.08381 0" quat="0.707107 0 0 -0.707107">
              <body name="RF_THIGH">
                <inertial pos="0.0308147 4.64995e-05 -0.245696" quat="0.992775 -0.00512735 -0.0806685 0.0886811" mass="3.071" diaginertia="0.0302511 0.0298933 0.00418451" />
                <joint name="RF_HFE" range="-1.6 1.6" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
                <frame quat="0.707107 0 0 0.707107">
                  <frame pos="0 -0.1003 -0.285" quat="0.707107 0 0 -0.707107">
                    <geom size="0.06 0.04" pos="-0.07 0 0" quat="0.707107 0 0.707107 0" type="cylinder" />
                    <body name="RF_SHANK">
                      <inertial pos="0.005462 0.0612528 -0.0806598" quat="0.992934 0.115904 -0.00105487 0.0254421" mass="0.58842" diaginertia="0.0101637 0.00923838 0.00111927" />
                      <joint name="RF_KFE" range="-2.6 0" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
                      <geom size="0.0175 0.1" pos="0.01 0.1 -0.2" type="cylinder" />
                      <body name="RF_FOOT" pos="0.01305 0.08795 -0.31547">
                        <geom name="RF_foot" size="0.03" rgba="0.1 0.1 0.1 1" />
                      </body>
                    </body>
                  </frame>
                </frame>
                <geom name="RF_thigh_visual" size="0.04 0.151067" pos="0.05015 0 -0.1425" quat="0.98572 0 -0.16839 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.8 0.3 0.1 1" />
              </body>
            </frame>
          </frame>
        </body>
      </frame>
      <frame pos="-0.2999 0.104 0" quat="0 0 0.965926 -0.258819">
        <body name="LH_HIP" quat="1 0 0 0">
          <inertial pos="0.0567633 0.015294 -0.00829784" quat="0.13524 0.679072 0.127985 0.710065" mass="2.781" diaginertia="0.00585928 0.0049205 0.00329064" />
          <joint name="LH_HAA" range="-0.7 0.7" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
          <frame quat="0 0 0.965926 -0.258819">
            <frame pos="-0.0599 0.08381 0" quat="0.707107 0 0 0.707107">
              <body name="LH_THIGH">
                <inertial pos="0.0308147 4.64995e-05 -0.245696" quat="0.992775 -0.00512735 -0.0806685 0.0886811" mass="3.071" diaginertia="0.0302511 0.0298933 0.00418451" />
                <joint name="LH_HFE" range="-1.6 1.6" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
                <frame quat="0.707107 0 0 -0.707107">
                  <frame pos="0 0.1003 -0.285" quat="0.707107 0 0 0.707107">
                    <geom size="0.06 0.04" pos="-0.07 0 0" quat="0.707107 0 0.707107 0" type="cylinder" />
                    <body name="LH_SHANK">
                      <inertial pos="0.005462 0.0612528 -0.0806598" quat="0.992934 0.115904 -0.00105487 0.0254421" mass="0.58842" diaginertia="0.0101637 0.00923838 0.00111927" />
                      <joint name="LH_KFE" range="0 2.6" actuatorfrcrange="-80 80" armature="0.01" axis="1 0 0" limited="true" />
                      <geom size="0.0175 0.1" pos="0.01 0.1 -0.2" type="cylinder" />
                      <body name="LH_FOOT" pos="0.01305 0.08795 -0.31547">
                        <geom name="LH_foot" size="0.03" rgba="0.1 0.1 0.1 1" />
                      </body>
                    </body>
                  </frame>
                </frame>
                <geom name="LH_thigh_visual" size="0.04 0.151067" pos="0.05015 0 -0.1425" quat="0.98572 0 -0.16839 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.8 0.3 0.1 1" />
              </body>
            </frame>
          </frame>
        </body>
      </frame>
      <frame pos="-0.2999 -0.104 0" quat="0 0 -0.965926 -0.258819">
        <body name="RH_HIP" quat="1 0 0 0">
          <inertial pos="0.0566606 -0.015294 -0.00829784" quat="-0.127978 0.709783 -0.135278 0.679359" mass="2.781" diaginertia="0.00585729 0.00491868 0.00329081" />
          <joint name="RH_HAA" range="-0.7 0.7" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
          <frame quat="0 0 -0.965926 -0.258819">
            <frame pos="-0.0599 -0.08381 0" quat="0.707107 0 0 -0.707107">
              <body name="RH_THIGH">
                <inertial pos="0.0308147 4.64995e-05 -0.245696" quat="0.993166 -0.00515244 -0.0806591 0.0841973" mass="3.071" diaginertia="0.03025 0.0298943 0.00418465" />
                <joint name="RH_HFE" range="-1.6 1.6" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
                <frame quat="0.707107 0 0 0.707107">
                  <frame pos="0 -0.1003 -0.285" quat="0.707107 0 0 -0.707107">
                    <geom size="0.06 0.04" pos="-0.07 0 0" quat="0.707107 0 0.707107 0" type="cylinder" />
                    <body name="RH_SHANK">
                      <inertial pos="0.005462 -0.0612528 -0.0806598" quat="0.992934 -0.115904 -0.00105487 -0.0254421" mass="0.58842" diaginertia="0.0101637 0.00923838 0.00111927" />
                      <joint name="RH_KFE" range="0 2.6" actuatorfrcrange="-80 80" armature="0.01" axis="-1 0 0" limited="true" />
                      <geom size="0.0175 0.1" pos="0.01 -0.1 -0.2" type="cylinder" />
                      <body name="RH_FOOT" pos="0.01305 -0.08795 -0.31547">
                        <geom name="RH_foot" size="0.03" rgba="0.1 0.1 0.1 1" />
                      </body>
                    </body>
                  </frame>
                </frame>
                <geom name="RH_thigh_visual" size="0.04 0.151067" pos="0.05015 0 -0.1425" quat="0.98572 0 -0.16839 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.8 0.3 0.1 1" />
              </body>
            </frame>
          </frame>
        </body>
      </frame>
    </body>
  </worldbody>
  <actuator>
    <general name="LF_HAA" joint="LF_HAA" ctrlrange="-0.7 0.7" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="LF_HFE" joint="LF_HFE" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="LF_KFE" joint="LF_KFE" ctrlrange="-2.6 0" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RF_HAA" joint="RF_HAA" ctrlrange="-0.7 0.7" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RF_HFE" joint="RF_HFE" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RF_KFE" joint="RF_KFE" ctrlrange="-2.6 0" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="LH_HAA" joint="LH_HAA" ctrlrange="-0.7 0.7" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="LH_HFE" joint="LH_HFE" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="LH_KFE" joint="LH_KFE" ctrlrange="0 2.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RH_HAA" joint="RH_HAA" ctrlrange="-0.7 0.7" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RH_HFE" joint="RH_HFE" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
    <general name="RH_KFE" joint="RH_KFE" ctrlrange="0 2.6" ctrllimited="true" forcelimited="true" forcerange="-80 80" input="pos" biastype="affine" gainprm="80" biasprm="0 -80 -2" />
  </actuator>
</mujoco>
