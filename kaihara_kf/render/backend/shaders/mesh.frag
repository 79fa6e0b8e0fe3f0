#version 330 core
// kaihara_kf: pyrender 0.2.2's shaders/mesh.frag (MIT licence, Matthew Matl), specialised to
// what a contact sheet draws: metallic-roughness material without textures, vertex normals,
// directional lights only, no shadow maps. The arithmetic is pyrender's, term for term; only
// the general parts (textures, point and spot lights, shadows, glossy materials) are gone and
// the light loop has a constant bound the compiler can unroll; pow(c, 5) is multiplied out. On llvmpipe the general shader
// spent ~80 % of a sheet's rendering time in light loops over dynamically indexed uniform arrays.

struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
};

uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform vec3 cam_pos;
uniform vec3 ambient_light;

in vec3 frag_position;
in vec3 frag_normal;

out vec4 frag_color;

const float PI = 3.141592653589793;
const float min_roughness = 0.04;

void main()
{
    vec4 color = vec4(vec3(0.0), 1.0);
    float roughness = clamp(material.roughness_factor, min_roughness, 1.0);
    float metallic = clamp(material.metallic_factor, 0.0, 1.0);
    vec4 base_color = material.base_color_factor;
    vec3 dialectric_spec = vec3(min_roughness);
    vec3 c_diff = mix(vec3(0.0), base_color.rgb * (1 - min_roughness), 1.0 - metallic);
    vec3 f0 = mix(dialectric_spec, base_color.rgb, metallic);
    vec3 n = frag_normal;  // pyrender's get_normal(): the interpolated normal as is
    vec3 v = normalize(cam_pos - frag_position);
    // Per-material terms of pyrender's geometric_occlusion and microfacet_distribution.
    float r = roughness + 1.0;
    float k = r * r / 8.0;
    float a = roughness * roughness;
    float a2 = a * a;

    for (int i = 0; i < MAX_DIRECTIONAL_LIGHTS; i++) {
        if (i >= n_directional_lights) break;
        vec3 l = normalize(-1.0 * directional_lights[i].direction);
        vec3 radiance = directional_lights[i].intensity * directional_lights[i].color;
        vec3 h = normalize(l + v);
        float nl = clamp(dot(n, l), 0.001, 1.0);
        float nv = clamp(abs(dot(n, v)), 0.001, 1.0);
        float nh = clamp(dot(n, h), 0.0, 1.0);
        float vh = clamp(dot(v, h), 0.0, 1.0);
        float c = clamp(1.0 - vh, 0.0, 1.0);
        float c2 = c * c;
        vec3 F = f0 + (1.0 - f0) * (c2 * c2 * c);  // pyrender: pow(c, 5.0)
        float G = (nv / (nv * (1.0 - k) + k)) * (nl / (nl * (1.0 - k) + k));
        float nh2 = nh * nh;
        float denom = (nh2 * (a2 - 1.0) + 1.0);
        float D = a2 / (PI * denom * denom);
        vec3 diffuse_contrib = (1.0 - F) * c_diff / PI;
        vec3 spec_contrib = F * G * D / (4.0 * nl * nv + 0.001);
        color.xyz += nl * radiance * (diffuse_contrib + spec_contrib);
    }
    color.xyz += base_color.xyz * ambient_light;
    vec3 emissive = material.emissive_factor;
    color.xyz += emissive * material.emissive_factor;
    frag_color = clamp(vec4(pow(color.xyz, vec3(1.0/2.2)), color.a * base_color.a), 0.0, 1.0);
}
