<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="gain" instantiationToken="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  description="y = enable ? k*u + n : 0, and unit probes" generationTool="skidsteer-cosim tests"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="gain" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" providesDirectionalDerivatives="true"/>
  <UnitDefinitions>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/><DisplayUnit name="cm" factor="0.1"/></Unit>
    <Unit name="inch"><BaseUnit m="1" factor="0.0254"/></Unit>
    <Unit name="degC"><BaseUnit K="1" offset="273.15"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="0" description="gain input"/>
    <Int32 name="n" valueReference="2" causality="input" variability="discrete" start="0" description="integer offset"/>
    <Boolean name="enable" valueReference="3" causality="input" variability="discrete" start="true" description="output on"/>
    <Float64 name="k" valueReference="4" causality="parameter" variability="fixed" start="2" min="-100" max="100" description="gain"/>
    <Float64 name="y" valueReference="5" causality="output" variability="continuous" description="k*u + n"/>
    <Float64 name="L" valueReference="6" causality="input" variability="continuous" unit="mm" displayUnit="cm" start="0" description="a length"/>
    <Float64 name="L_inch" valueReference="7" causality="output" variability="continuous" unit="inch" description="L in inch"/>
    <Float64 name="T" valueReference="8" causality="output" variability="constant" unit="degC" start="20" description="a temperature"/>
    <Float32 name="y32" valueReference="9" causality="output" variability="continuous" description="y as Float32"/>
    <Int8 name="n8" valueReference="10" causality="output" variability="discrete" description="n clamped to Int8"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="5"/>
    <Output valueReference="7"/>
    <Output valueReference="8"/>
    <Output valueReference="9"/>
    <Output valueReference="10"/>
  </ModelStructure>
</fmiModelDescription>
