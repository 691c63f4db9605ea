<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="msdhold" instantiationToken="{a3d9e5f1-2c47-4b8e-9f60-7e1d2c3b4a56}"
  description="mass-spring-damper driven by a force that a Boolean input disconnects" generationTool="skidsteer-cosim tests">
  <ModelExchange modelIdentifier="msdhold" canGetAndSetFMUState="true" providesDirectionalDerivatives="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="x" valueReference="1" causality="output" variability="continuous" initial="exact" unit="m" start="0.1" description="position"/>
    <Float64 name="der(x)" valueReference="2" causality="local" variability="continuous" initial="calculated" unit="m/s" derivative="1"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" initial="exact" unit="m/s" start="0" description="velocity"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated" unit="m/s2" derivative="3"/>
    <Float64 name="F" valueReference="5" causality="input" variability="continuous" unit="N" start="0" description="applied force"/>
    <Float64 name="m" valueReference="6" causality="parameter" variability="fixed" unit="kg" start="1" min="0"/>
    <Float64 name="c" valueReference="7" causality="parameter" variability="fixed" unit="N.s/m" start="0.4"/>
    <Float64 name="k" valueReference="8" causality="parameter" variability="fixed" unit="N/m" start="4"/>
    <Boolean name="hold" valueReference="9" causality="input" variability="discrete" start="false" description="true: the force is disconnected"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <ContinuousStateDerivative valueReference="2"/>
    <ContinuousStateDerivative valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
